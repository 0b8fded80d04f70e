"""Record the results of commit 243c9a6 (before the plug-in API) for the bit-for-bit tests.

Run from the repository root at that commit: ``python tests/data/before_plugins/record.py DIR``.
"""
import json, os, sys
os.environ["OPENBLAS_NUM_THREADS"] = "1"
from evaluation.core.config import EpisodeConfig
from evaluation.core.mission import run_episode
out = sys.argv[1]
cases = [dict(objective=o, budget=30.0, seed=1) for o in ("aefe", "efe", "ei", "ucb", "mi", "var", "coverage")]
cases += [dict(objective="aefe", planner="de+casadi", budget=20.0, seed=2),
          dict(objective="ei", planner="casadi", budget=20.0, seed=3),
          dict(objective="efe", fixed_noise=True, refit_every=2, budget=25.0, seed=4, start=(4.0, 15.0)),
          dict(objective="ucb", horizon=2, search_box="domain", y_best="mean", gp_fit="fixed", gp_mean="zero",
               budget=25.0, seed=5, de_maxiter=6, de_popsize=4, field="assets/fields/narrow_bumps.json"),
          dict(objective="aefe", world="mujoco", budget=12.0, seed=0),
          dict(objective="coverage", world="mujoco", terrain="flat", budget=10.0, seed=3)]
for k, case in enumerate(cases):
    config = EpisodeConfig(**case).validate_with_field()
    result = run_episode(config)
    name = f"{k:02d}_{config.run_name}"
    with open(f"{out}/{name}.json", "w") as fh:
        json.dump(result, fh, indent=1, allow_nan=False)
    print(name, len(result["samples"]), result["metrics"]["rmse"][-1], flush=True)
