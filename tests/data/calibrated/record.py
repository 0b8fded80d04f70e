"""Record the missions of the calibrated rover and of energy budgets (issue 21) for
tests/test_calibrated_missions.py: ``python tests/data/calibrated/record.py tests/data/calibrated [WORLD]``
from the repository root (with WORLD, only that world's missions: the MuJoCo ones were recorded
again at 0.9.0 for issue 35, whose reserve keeps a brake from the rover's speed, not 5 s of the
worst case, and records its parts)."""
import json, os, sys
os.environ["OPENBLAS_NUM_THREADS"] = "1"
from evaluation.core.config import EpisodeConfig
from evaluation.core.mission import run_episode
out = sys.argv[1]
cases = [dict(objective="aefe", world="mujoco", budget=12.0, seed=0),
         dict(objective=None, planner="coverage", world="mujoco", terrain="flat", budget=12.0, seed=3),
         dict(objective="aefe", world="mujoco", budget_kind="energy", budget=1.5, seed=0),
         dict(objective="aefe", world="kinematic", budget_kind="energy", budget=2.0, seed=1),
         dict(objective="ei", planner="de+casadi", world="kinematic", budget_kind="energy", budget=1.5, seed=2),
         dict(objective="aefe", world="kinematic", budget_kind="energy", budget=3.0, seed=4, rovers=2,
              budget_sharing="per-rover")]
for case in [c for c in cases if len(sys.argv) < 3 or c["world"] == sys.argv[2]]:
    config = EpisodeConfig(**case).validate_with_field()
    result = run_episode(config)
    name = config.run_name + ("_energy" if config.budget_kind == "energy" else "")
    with open(f"{out}/{name}.json", "w") as fh:
        json.dump(result, fh, indent=1, allow_nan=False)
    print(name, result["status"], len(result["samples"]), result["metrics"]["rmse"][-1], result.get("energy"))
