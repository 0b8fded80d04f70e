"""Record today's results (commit 964deb7, zero prior mean) for the bit-for-bit tests."""
import json, os, sys
os.environ["OPENBLAS_NUM_THREADS"] = "1"
from evaluation.core.config import EpisodeConfig
from evaluation.core.mission import run_episode
out = sys.argv[1]
cases = [dict(objective=o, budget=30.0, seed=1) for o in ("aefe", "efe", "ei", "ucb", "mi", "var", "coverage")]
cases += [dict(objective="aefe", planner="de+casadi", budget=20.0, seed=2),
          dict(objective="ei", planner="casadi", budget=20.0, seed=3),
          dict(objective="efe", fixed_noise=True, refit_every=2, budget=25.0, seed=4, start=(4.0, 15.0)),
          dict(objective="aefe", world="mujoco", budget=12.0, seed=0)]
for case in cases:
    config = EpisodeConfig(**case).validate_with_field()
    result = run_episode(config)
    name = config.run_name + ("_fixednoise" if config.fixed_noise else "")
    with open(f"{out}/{name}.json", "w") as fh:
        json.dump(result, fh, indent=1, allow_nan=False)
    print(name, len(result["samples"]), result["metrics"]["rmse"][-1])
