"""The GP belief against BoTorch itself: ``python -m evaluation.studies.botorch_check [--out FILE.md]``.

Needs ``torch`` and ``botorch``, which rover-ipp does not depend on: run it in an environment
that has them (``pip install torch botorch`` beside rover-ipp), outside the test suite.

For each data set it builds BoTorch's ``SingleTaskGP`` (``Normalize`` inputs over the domain,
``Standardize`` outputs, its default priors, constraints and ``ConstantMean``), in float64, and:

* **same hyperparameters**: loads :func:`planners.gp_fit.fit_gp`'s lengthscales, noise and constant
  into BoTorch's model, and compares the latent posterior mean and variance at 400 points
  (field units), and BoTorch's own loss ``-N * mll`` with this project's loss at that point;
* **MAP**: fits BoTorch's model with ``fit_gpytorch_mll`` and evaluates both fits under this
  project's loss (unprofiled, at each fit's own constant): ours should be at least as good.

Its interface is :data:`STUDY` (:class:`~evaluation.studies.base.Study`); it has no
``rover-ipp`` command. This module imports only the standard library when it loads.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

from .base import Study, no_configs

if TYPE_CHECKING:
    import numpy as np

DOMAIN = ((0.0, 20.0), (0.0, 20.0))  # m: x and y bounds


def data_sets() -> list[tuple[str, np.ndarray, np.ndarray]]:
    """``(name, points (N, 2) m, values (N,))``: the paper's field and others, spread, clustered
    and as an aEFE mission gathers them."""
    import numpy as np

    from rover_env import default_field

    from ..core.config import EpisodeConfig
    from ..core.mission import run_episode

    field, rng = default_field(), np.random.default_rng(7)
    other = lambda p: np.sin(p[:, 0] / 2.0) * np.cos(p[:, 1] / 3.0) + 0.1 * p[:, 0]  # noqa: E731
    sets = []
    for n in (8, 20, 60, 150, 300):
        x = rng.uniform(0.0, 20.0, (n, 2))
        sets.append((f"paper field, spread, N = {n}", x, field(x) + 0.3 * rng.normal(size=n)))
    centres = np.array([[5.0, 6.0], [5.0, 16.0], [14.0, 10.0]])
    for n in (30, 80):
        x = np.clip(centres[rng.integers(0, 3, n)] + rng.normal(0.0, 1.0, (n, 2)), 0.0, 20.0)
        sets.append((f"paper field, clustered, N = {n}", x, field(x) + 0.3 * rng.normal(size=n)))
        sets.append((f"sine field, clustered, N = {n}", x, other(x) + 0.3 * rng.normal(size=n)))
    mission = run_episode(EpisodeConfig(objective="aefe", seed=0))
    x = np.array([[s["x"], s["y"]] for s in mission["samples"]])[:150]
    y = np.array([s["value"] for s in mission["samples"]])[:150]
    sets.append((f"aEFE mission seed 0, first {len(y)} readings", x, y))
    return sets


def _botorch_model(points, values):
    import numpy as np
    import torch
    from botorch.models import SingleTaskGP
    from botorch.models.transforms import Normalize, Standardize

    train_x = torch.tensor(points, dtype=torch.float64)
    train_y = torch.tensor(values, dtype=torch.float64).unsqueeze(-1)
    bounds = torch.tensor(np.asarray(DOMAIN).T, dtype=torch.float64)
    return SingleTaskGP(train_x, train_y, input_transform=Normalize(d=2, bounds=bounds),
                        outcome_transform=Standardize(m=1))


def _botorch_loss(model) -> float:
    """BoTorch's training loss ``-N * mll`` (priors included) at the model's parameters."""
    import torch
    from gpytorch.mlls import ExactMarginalLogLikelihood

    mll = ExactMarginalLogLikelihood(model.likelihood, model)
    model.train()
    with torch.no_grad():
        value = mll(model(*model.train_inputs), model.train_targets)
    return -float(value) * len(model.train_targets)


def _load(model, lengthscales, noise, constant) -> None:
    import torch

    with torch.no_grad():
        model.covar_module.lengthscale = torch.tensor([list(lengthscales)], dtype=torch.float64)
        model.likelihood.noise = torch.tensor([noise], dtype=torch.float64)
        model.mean_module.constant.fill_(constant)


def _our_loss_at(points, values, lengthscales, noise, constant) -> float:
    """This project's MAP loss at ``(l, s2, c)``, the constant not profiled."""
    import numpy as np

    from planners.gp import normalise
    from planners.gp_fit import negative_log_posterior

    mean, std = values.mean(), values.std(ddof=1)
    targets = (values - mean) / std - constant
    theta = np.log([*lengthscales, noise])
    return negative_log_posterior(theta, normalise(points, np.asarray(DOMAIN)), targets, mean="zero")[0]


def check(name, points, values) -> dict:
    """One data set against BoTorch: the posterior differences at equal hyperparameters (field
    units), both losses there, and each fit under this project's loss."""
    import numpy as np
    import torch
    from botorch.fit import fit_gpytorch_mll
    from gpytorch.mlls import ExactMarginalLogLikelihood

    from planners.gp_fit import fit_gp

    ours = fit_gp(np.asarray(DOMAIN), points, values)
    hyper = ours.posterior.hyperparameters
    model = _botorch_model(points, values)
    _load(model, hyper.lengthscales, hyper.noise_variance, hyper.constant_mean)
    query = np.random.default_rng(0).uniform(0.0, 20.0, (400, 2))
    model.eval()
    with torch.no_grad():
        posterior = model.posterior(torch.tensor(query, dtype=torch.float64))
        bt_mean = posterior.mean.squeeze(-1).numpy()
        bt_var = posterior.variance.squeeze(-1).numpy()
    mean, var = ours.posterior.predict(query)
    same_point_loss = _botorch_loss(model)

    fitted = _botorch_model(points, values)
    fit_gpytorch_mll(ExactMarginalLogLikelihood(fitted.likelihood, fitted))
    bt_ls = fitted.covar_module.lengthscale.detach().numpy().reshape(-1)
    bt_noise = float(fitted.likelihood.noise.detach().numpy().reshape(-1)[0])
    bt_constant = float(fitted.mean_module.constant.detach())
    return {
        "name": name, "n": len(values),
        "mean_diff": float(np.max(np.abs(mean - bt_mean))), "var_diff": float(np.max(np.abs(var - bt_var))),
        "loss_ours": ours.loss, "loss_botorch_same_point": same_point_loss,
        "loss_botorch_fit": _our_loss_at(points, values, bt_ls, bt_noise, bt_constant),
        "ours": (*hyper.lengthscales, hyper.noise_variance, hyper.constant_mean),
        "botorch": (*bt_ls, bt_noise, bt_constant),
    }


def table(rows: list[dict]) -> str:
    lines = ["| data set | N | max abs mean diff | max abs var diff | our loss | BoTorch's loss there "
             "| BoTorch fit, our loss | ours - BoTorch | our l1, l2, s2, c | BoTorch's l1, l2, s2, c |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        fmt = lambda v: ", ".join(f"{x:.3g}" for x in v)  # noqa: E731
        lines.append(f"| {r['name']} | {r['n']} | {r['mean_diff']:.1e} | {r['var_diff']:.1e} | {r['loss_ours']:.4f} "
                     f"| {r['loss_botorch_same_point']:.4f} | {r['loss_botorch_fit']:.4f} "
                     f"| {r['loss_ours'] - r['loss_botorch_fit']:+.4f} | {fmt(r['ours'])} | {fmt(r['botorch'])} |")
    return "\n".join(lines) + "\n"


def failed(row: dict) -> bool:
    """Whether a :func:`check` row fails: a posterior off by more than 1e-6 at equal
    hyperparameters, our MAP worse than BoTorch's, or BoTorch's loss not ours at our point."""
    return not (max(row["mean_diff"], row["var_diff"]) <= 1e-6 and row["loss_ours"] <= row["loss_botorch_fit"] + 1e-6
                and math.isclose(row["loss_ours"], row["loss_botorch_same_point"], abs_tol=1e-6))


def run_check(out: Path | None = None) -> int:
    """Every data set checked (torch and botorch needed): the table and a summary printed, and
    written to ``out`` too if given; returns how many data sets failed (:func:`failed`)."""
    rows = [check(*data) for data in data_sets()]
    text = table(rows)
    worst = max(max(r["mean_diff"], r["var_diff"]) for r in rows)
    worse_fits = [r["name"] for r in rows if r["loss_ours"] > r["loss_botorch_fit"] + 1e-6]
    text += (f"\nWorst posterior difference at equal hyperparameters: {worst:.1e}. "
             f"Our MAP worse than BoTorch's in {len(worse_fits)} of {len(rows)} data sets"
             f"{': ' + ', '.join(worse_fits) if worse_fits else ''}.\n")
    print(text, end="")
    if out is not None:
        out.write_text(text)
    return sum(failed(r) for r in rows)


def main(argv=None) -> int:
    import argparse

    parser = argparse.ArgumentParser(prog="python -m evaluation.studies.botorch_check", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="also write the markdown table here")
    args = parser.parse_args(argv)
    try:
        import botorch  # noqa: F401
    except ImportError:
        print("botorch_check: needs torch and botorch (pip install torch botorch)")
        return 2
    return 1 if run_check(args.out) else 0


STUDY = Study(name="botorch_check", help="the GP belief against BoTorch itself (needs torch and botorch)",
              configs=no_configs, run=run_check, report=None, figure=None)


if __name__ == "__main__":
    raise SystemExit(main())
