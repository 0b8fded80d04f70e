"""``rover-ipp calibrate-energy``: the energy model's coefficients fitted to MuJoCo drives.

The lone MuJoCo rover drives ``--segments`` random segments on procedural terrains (a fresh
terrain every :data:`SEGMENTS_PER_TERRAIN`), each the first segment of a random via-point plan
from where it stands (:func:`random_plan`: :data:`HORIZON` via-points, the first in a uniformly
random direction, so the turn from the rover's heading is random too; the segment's arc length
within :data:`SEGMENT_LENGTHS`), as the planner would commit it, with no reading time. Each
segment's features are the planner's own prediction of it
(:meth:`planners.energy.EnergyModel.spline_features` of the spline's first segment, from the
rover's yaw, on the terrain's heights), its energy what the physics measured (drive and brake,
:attr:`rover_env.contract.Arrival.energy`). Segments that did not reach their goal (stuck,
timed out, flipped) are left out and counted.

The coefficients are the non-negative least squares fit (:func:`fit_coefficients`) on a
training split, of the *relative* errors (each row divided by its measured energy: a 0.1 Wh
segment weighs as much as a 1 Wh one), made robust by Huber reweighting; :data:`HELD_OUT_FRACTION` of the segments are held out
and the median and 90th percentile of their relative errors reported. A fit needs
:data:`SEGMENTS_PER_COEFFICIENT` training segments a coefficient: fewer ``--segments`` than
:func:`min_segments` are refused before any drive. The fit is installed (:func:`install`) in the
cache file (:func:`evaluation.core.energy.cache_path`), from which energy budgets then plan, and
with ``--write`` in the package's shipped file too, only if its held-out p90 relative error is no
worse than that of each model it would replace, on the same held-out segments (``--force``:
whatever it is); else those are left as they are, the fit is kept aside in
:data:`CANDIDATE` (in ``--out DIR``, else beside the cache), one line on stderr says so with
both errors, and the exit status is still 0. ``--out DIR`` writes every segment
(``energy_calibration.json``) and the predicted-against-measured figure
(``energy_calibration.png``). The JSON summary is printed on stdout, its ``installation`` the
decision.
"""

from __future__ import annotations

from pathlib import Path

from .base import Study, no_configs

NAME, HELP = "calibrate-energy", ("fit the energy model to MuJoCo drives on the procedural terrain (least squares "
                                  "over a few hundred segments), report its held-out error per segment and keep it "
                                  "in the cache")
SEGMENTS = 300  # segments driven by default: 67 s here on an idle machine (2 cores), about two minutes busy
MAX_SEGMENTS = 20_000  # each a few seconds of physics
SEGMENT_LENGTHS = (0.3, 5.0)  # m: a segment's arc length, delta to L_max at the defaults
SEGMENTS_PER_TERRAIN = 50  # a fresh procedural terrain (and start) after this many segments
HELD_OUT_FRACTION = 0.3  # of the segments, held out of the fit to measure its error
HORIZON = 3  # via-points of each random plan: the default config's
VIA_MARGIN = 2.0  # m: via-points stay this far inside the field's domain
LATER_STEPS = (0.5, 5.0)  # m: the later via-points' distances from the one before
PLAN_TRIES = 1000  # random plans drawn before a start counts as boxed in
DISTANCE_BUDGET = 1e5  # m: the calibration world's budget, never reached
OUTPUTS = ("energy_calibration.json", "energy_calibration.png")
HUBER_K = 1.345  # Huber's threshold, in standard deviations of the relative residuals (95% efficiency)
HUBER_ITERATIONS = 30  # reweighting rounds of the fit
MISSIONS = 3  # aEFE missions whose segments check the fit (--missions)
MISSION_BUDGET_WH = 15.0  # each one's energy budget: about 45 segments
SEGMENTS_PER_COEFFICIENT = 5  # training segments a fit needs for each coefficient (see min_segments)
ERROR_STATISTIC = "p90_relative_error"  # the held-out error a new fit must not make worse to be installed
CANDIDATE = "energy_model_candidate.json"  # a fit kept aside: an energy model file, for --force or a copy


class TooFewSegments(RuntimeError):
    """Too few segments reached their goal to train the fit (:func:`min_segments`)."""


def held_out_count(used: int) -> int:
    """Of ``used`` segments, how many are held out of the fit: :data:`HELD_OUT_FRACTION`,
    rounded, and at least one."""
    return max(1, int(round(HELD_OUT_FRACTION * used)))


def min_segments() -> int:
    """The fewest ``--segments`` allowed: those whose split (:func:`held_out_count` held out)
    leaves :data:`SEGMENTS_PER_COEFFICIENT` training segments for each of the model's
    coefficients (5 x 5 = 25 to train on, 10 held out: 35).

    Why 5 a coefficient: a least-squares fit of F coefficients to n segments has n - F residuals
    to tell noise from signal (the Huber reweighting takes its scale from them); near n = F it
    follows its segments' noise (2 for 5 coefficients missed the held-out one by 110%, 8 by a p90
    of 107%). 5 to 10 observations a coefficient is the common rule; 5 keeps the smallest run to
    seconds (35 segments: 5 s), and :func:`install` guards the rest."""
    from planners.energy import ENERGY_FEATURES

    need, total = SEGMENTS_PER_COEFFICIENT * len(ENERGY_FEATURES), 2
    while total - held_out_count(total) < need:
        total += 1
    return total


def fit_coefficients(features, energies, iterations: int = HUBER_ITERATIONS):
    """``(F,)`` coefficients ``c >= 0`` fitting ``f_i . c`` to ``E_i`` in relative error, robustly:
    scipy's NNLS on the rows divided by their energies (a 0.1 Wh segment weighs as much as a 1 Wh
    one), then ``iterations`` rounds of Huber reweighting (each row's weight ``min(1, k s /
    |r_i|)`` on its relative residual ``r_i``, with ``k`` = :data:`HUBER_K` and ``s`` the
    residuals' median absolute deviation, scaled to a standard deviation). A few segments the
    features cannot explain (a short curl of the spline the controller cuts, a turn taken the
    long way) would otherwise pull every coefficient. ``features (N, F)``, ``energies (N,)`` Wh,
    each > 0; noiseless rows are fitted exactly."""
    import numpy as np
    from scipy.optimize import nnls

    features, energies = np.asarray(features, dtype=float), np.asarray(energies, dtype=float)
    if features.ndim != 2 or energies.shape != features.shape[:1] or not np.all(energies > 0):
        raise ValueError(f"features must be (N, F) and energies (N,) > 0, got {features.shape} and {energies.shape}")
    rows, weights = features / energies[:, None], np.ones(len(energies))
    for _ in range(iterations + 1):
        coefficients, _ = nnls(rows * weights[:, None], weights)
        residuals = rows @ coefficients - 1.0  # relative
        scale = 1.4826 * float(np.median(np.abs(residuals - np.median(residuals))))
        if scale <= 1e-12:
            break
        weights = np.sqrt(np.minimum(1.0, HUBER_K * scale / np.maximum(np.abs(residuals), 1e-300)))
    return coefficients


def relative_errors(coefficients, features, energies):
    """``(N,)``: ``|f_i . c - E_i| / E_i`` of each segment."""
    import numpy as np

    energies = np.asarray(energies, dtype=float)
    return np.abs(np.asarray(features, dtype=float) @ np.asarray(coefficients, dtype=float) - energies) / energies


def random_plan(rng, start, basis, domain, samples: int, lengths=SEGMENT_LENGTHS):
    """A random plan from ``start (2,)`` m: ``(control (n + 1, 2), first_segment (samples,
    2))``, its via-points at least :data:`VIA_MARGIN` inside ``domain (2, 2)``, the first in a
    uniformly random direction at a uniform chord, the later ones :data:`LATER_STEPS` m apart in
    random directions, the spline's first segment (sampled as a planner samples it) of arc
    length within ``lengths`` m; None if :data:`PLAN_TRIES` draws found none."""
    import numpy as np

    from planners.paths import polyline_length

    lo, hi = domain[:, 0] + VIA_MARGIN, domain[:, 1] - VIA_MARGIN
    for _ in range(PLAN_TRIES):
        steps = np.concatenate([rng.uniform(*lengths, 1), rng.uniform(*LATER_STEPS, basis.horizon - 1)])
        angles = rng.uniform(-np.pi, np.pi, basis.horizon)
        via = start + np.cumsum(steps[:, None] * np.stack([np.cos(angles), np.sin(angles)], axis=-1), axis=0)
        if np.any(via < lo) or np.any(via > hi):
            continue
        control = basis.control_points(start, via)
        segment = np.clip(basis.sample_segment(control, 0, samples), domain[:, 0], domain[:, 1])
        if lengths[0] <= polyline_length(segment) <= lengths[1]:
            return control, segment
    return None


def calibration_world(seed: int, start):
    """The lone MuJoCo rover on a procedural terrain drawn from ``seed``, at ``start (2,)`` m, with
    a distance budget it never reaches and no reading time: a :class:`MissionWorld`, reset."""
    import numpy as np

    from rover_env.contract import BudgetShare
    from rover_env.fields import default_field

    from ..core.components import WORLDS

    world = WORLDS.get("mujoco").build(
        {}, field=default_field(), seed=seed, starts=np.asarray([start], dtype=float),
        budget=BudgetShare(DISTANCE_BUDGET, 1, "team", kind="distance"), num_initial=1, sensor_noise_std=0.3,
        min_step_length=SEGMENT_LENGTHS[0], terrain="procedural", energy_model=None, reading_time=0.0,
        reading_power=0.0)
    world.reset()
    return world


def drive_segments(count: int, seed: int = 0, progress=None) -> dict:
    """Drive ``count`` random segments (see the module docstring) and return, for those that
    reached their goal, ``features (M, 5)``, ``energies (M,)`` Wh measured, ``lengths (M,)``
    m and ``terrains (M,)`` (which terrain each was driven on), and ``left_out`` (status ->
    count of the others) and ``simulated_seconds``. ``progress()`` is called after each."""
    import numpy as np

    from planners.energy import ENERGY_FEATURES, LENGTH, EnergyModel
    from planners.paths import SplineBasis
    from rover_env.fields import default_field

    from ..core.planning import terrain_grid

    features_of = EnergyModel((1.0,) * len(ENERGY_FEATURES))  # its features, not its prices
    basis, rng = SplineBasis(HORIZON), np.random.default_rng(seed)
    domain = np.asarray(default_field().domain, dtype=float)
    rows, energies, terrains, left_out, seconds = [], [], [], {}, 0.0
    world, terrain, terrains_used, on_terrain, driven = None, None, 0, 0, 0

    def close():
        nonlocal world, seconds
        if world is not None:
            seconds += world.mission_time()
            world.close()
            world = None

    try:
        while driven < count:
            if world is None or on_terrain >= SEGMENTS_PER_TERRAIN:  # a fresh terrain, at the domain's centre
                close()
                terrain_seed = int(np.random.SeedSequence([seed, terrains_used]).generate_state(1)[0])
                world, on_terrain, terrains_used = calibration_world(terrain_seed, domain.mean(axis=1)), 0, terrains_used + 1
                terrain = terrain_grid(world)
            start, heading = world.positions[0].copy(), float(world.headings[0])
            plan = random_plan(rng, start, basis, domain, world.segment_samples)
            if plan is None:  # boxed in: no plan from here keeps its via-points inside
                close()
                continue
            control, segment = plan
            features = features_of.spline_features(basis, control, heading, terrain)[0]
            world.commit(0, segment)
            arrival = world.advance()
            driven, on_terrain = driven + 1, on_terrain + 1
            if arrival.status == "reached":
                rows.append(features)
                energies.append(float(arrival.energy))
                terrains.append(terrains_used - 1)
            else:
                left_out[arrival.status] = left_out.get(arrival.status, 0) + 1
            if progress is not None:
                progress()
            if arrival.status == "flipped" or arrival.retired:
                close()
    finally:
        close()
    features = np.array(rows, dtype=float).reshape(-1, len(ENERGY_FEATURES))
    return {"features": features, "energies": np.array(energies), "lengths": features[:, LENGTH],
            "terrains": np.array(terrains, dtype=int), "left_out": left_out, "simulated_seconds": seconds}


def calibrate(count: int = SEGMENTS, seed: int = 0, progress=None) -> tuple[dict, dict]:
    """Drive ``count`` segments and fit the model: ``(summary, segments)``, the summary JSON
    (coefficients by feature, held-out median and p90 relative error, counts) and every
    segment's features, measured and predicted Wh and whether it was held out."""
    import time

    import numpy as np

    from planners.energy import ENERGY_FEATURES

    started = time.perf_counter()
    drives = drive_segments(count, seed, progress)
    features, energies = drives["features"], drives["energies"]
    used, need = len(energies), SEGMENTS_PER_COEFFICIENT * len(ENERGY_FEATURES)
    if used - held_out_count(used) < need:
        raise TooFewSegments(f"only {used} of {count} segments reached their goal ({drives['left_out']}): "
                             f"{max(0, used - held_out_count(used))} to train on, fewer than the {need} the fit "
                             f"needs ({SEGMENTS_PER_COEFFICIENT} a coefficient); nothing was installed: drive "
                             "more --segments")
    order = np.random.default_rng([seed, 1]).permutation(used)  # the split: apart from the plans' draws
    held = np.zeros(used, dtype=bool)
    held[order[:held_out_count(used)]] = True
    coefficients = fit_coefficients(features[~held], energies[~held])
    errors = relative_errors(coefficients, features, energies)
    summary = {
        "segments": count, "reached": used, "left_out": drives["left_out"], "train": int((~held).sum()),
        "held_out": int(held.sum()), "seed": seed,
        "coefficients": dict(zip(ENERGY_FEATURES, map(float, coefficients))),
        "median_relative_error": float(np.median(errors[held])),
        "p90_relative_error": float(np.percentile(errors[held], 90)),
        "train_median_relative_error": float(np.median(errors[~held])),
        "mean_segment_energy_wh": float(energies.mean()), "mean_segment_length_m": float(drives["lengths"].mean()),
        "simulated_seconds": drives["simulated_seconds"], "wall_seconds": time.perf_counter() - started,
    }
    segments = {"features": list(ENERGY_FEATURES), "rows": features.tolist(), "measured": energies.tolist(),
                "predicted": (features @ coefficients).tolist(), "held_out": held.tolist(),
                "terrain": drives["terrains"].tolist()}
    return summary, segments


def planner_segments(coefficients, missions: int, budget: float = MISSION_BUDGET_WH, progress=None) -> dict:
    """The fitted model on the segments a planner drives: ``missions`` aEFE missions (seeds 0,
    1, ...) in MuJoCo on the procedural terrain with an energy budget of ``budget`` Wh, planning
    with ``coefficients`` and no reading time; each step's predicted energy (the planner's own
    prediction of its first segment) against what the physics measured, for the steps that
    reached their goal. Returns ``{"missions", "steps", "median_relative_error",
    "p90_relative_error", "measured", "predicted"}``."""
    import dataclasses

    import numpy as np

    from ..core.config import EpisodeConfig
    from ..core.energy import energy_model
    from ..core.mission import run_episode

    measured, predicted = [], []
    for seed in range(missions):
        config = EpisodeConfig(world="mujoco", budget_kind="energy", budget=budget, seed=seed, reading_time=0.0,
                               reading_power=0.0).validate()
        config = dataclasses.replace(config, energy_model=energy_model(coefficients, 0.0, 0.0).to_dict())
        for step in run_episode(config)["plans"]:
            if step["step_status"] == "reached" and step.get("step_energy", 0.0) > 0.0:
                measured.append(step["step_energy"])
                predicted.append(step["predicted_energy"])
        if progress is not None:
            progress()
    measured, predicted = np.array(measured), np.array(predicted)
    errors = np.abs(predicted - measured) / measured
    return {"missions": missions, "budget_wh": budget, "steps": len(measured),
            "median_relative_error": float(np.median(errors)), "p90_relative_error": float(np.percentile(errors, 90)),
            "measured": measured.tolist(), "predicted": predicted.tolist()}


def figure(summary: dict, segments: dict):
    """Predicted against measured energy per segment (training and held-out), with the
    held-out median and p90 relative error: a matplotlib Figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    measured, predicted = np.array(segments["measured"]), np.array(segments["predicted"])
    held = np.array(segments["held_out"], dtype=bool)
    fig, ax = plt.subplots(figsize=(5.2, 5.0))
    ax.plot(measured[~held], predicted[~held], ".", color="0.6", ms=4, label=f"training ({(~held).sum()})")
    ax.plot(measured[held], predicted[held], ".", color="C3", ms=5, label=f"held out ({held.sum()})")
    top = 1.05 * max(measured.max(), predicted.max())
    check = summary.get("planner_segments")
    if check:
        ax.plot(check["measured"], check["predicted"], "x", color="C0", ms=4,
                label=f"aEFE missions' steps ({check['steps']}): median {100 * check['median_relative_error']:.1f}%, "
                      f"p90 {100 * check['p90_relative_error']:.1f}%")
        top = max(top, 1.05 * max(max(check["measured"]), max(check["predicted"])))
    ax.plot([0, top], [0, top], "k-", lw=0.8)
    ax.set_xlim(0, top), ax.set_ylim(0, top)
    ax.set_xlabel("measured energy per segment [Wh] (MuJoCo)")
    ax.set_ylabel("predicted energy [Wh] (energy model)")
    ax.set_title(f"held out: median {100 * summary['median_relative_error']:.1f}%, "
                 f"p90 {100 * summary['p90_relative_error']:.1f}% relative error", fontsize=9)
    ax.legend(fontsize=8, loc="upper left")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def keep(summary: dict, path: Path, note: str) -> Path:
    """Write the fit of ``summary`` as an energy model file at ``path``, atomically."""
    from planners.energy import ENERGY_FEATURES

    from ..core.energy import model_file
    from ..runs.results_io import write_json_atomic

    path.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(path, model_file([summary["coefficients"][name] for name in ENERGY_FEATURES], summary, note))
    return path


def held_out_error(coefficients, segments: dict) -> tuple[float, int]:
    """``(p90, count)``: the :data:`ERROR_STATISTIC` of ``coefficients`` on the held-out segments
    of ``segments`` (:func:`calibrate`'s record: ``rows``, ``measured``, ``held_out``), and how
    many they are."""
    import numpy as np

    held = np.asarray(segments["held_out"], dtype=bool)
    errors = relative_errors(coefficients, np.asarray(segments["rows"], dtype=float)[held],
                             np.asarray(segments["measured"], dtype=float)[held])
    return float(np.percentile(errors, 90)), int(held.sum())


def install(summary: dict, segments: dict, targets: dict, fallback: Path | None = None, force: bool = False,
            aside: Path | None = None, report=None) -> dict:
    """Install the fit of ``summary`` at each of ``targets`` (``{path: note}``, energy model
    files, :func:`keep`) if its held-out error (:func:`held_out_error` on ``segments``) is no
    worse than that of the model each target holds (a target with no sound model: ``fallback``'s,
    the one energy runs plan with then; none: nothing to compare), or with ``force``; else leave
    every target as it is and write the fit to ``aside`` (an energy model file). One line to
    ``report`` (default: stderr) says which, with both errors. Returns the decision: ``statistic``,
    ``held_out`` (segments), ``new`` (the fit's error), ``compared_with`` (``{file: its model's
    error}``), ``installed``, ``forced`` (installed although worse) and ``kept_aside`` (a path or
    None); it is recorded in the summary of each file written."""
    from planners.energy import ENERGY_FEATURES

    from ..core.energy import read_coefficients

    if report is None:
        import sys

        def report(line):
            print(line, file=sys.stderr)

    error, count = held_out_error([summary["coefficients"][name] for name in ENERGY_FEATURES], segments)
    compared, plans_with = {}, None
    for path in targets:
        source = Path(path)
        coefficients, _ = read_coefficients(source)
        if coefficients is None and fallback is not None:
            source = Path(fallback)
            coefficients, _ = read_coefficients(source)
        if coefficients is not None:
            compared.setdefault(str(source), held_out_error(coefficients, segments)[0])
            plans_with = plans_with or str(source)
    worse = {source: value for source, value in compared.items() if error > value}
    record = {"statistic": ERROR_STATISTIC, "held_out": count, "new": error, "compared_with": compared,
              "installed": bool(force or not worse), "forced": bool(force and worse), "kept_aside": None}
    errors = (f"held-out p90 relative error {error:.4f} on {count} segments is "
              f"{'worse' if worse else 'no worse'} than "
              f"{', '.join(f'{value:.4f} of {source}' for source, value in (worse or compared).items())}")
    if record["installed"]:
        for path, note in targets.items():
            keep({**summary, "installation": record}, Path(path), note)
        where = ", ".join(map(str, targets))
        if record["forced"]:
            line = f"installed the new fit in {where} (--force), although its {errors}"
        else:
            line = f"installed the new fit in {where}: " + (f"its {errors}" if compared else "no model to compare it with")
        line += "; energy runs now plan with it"
    else:
        record["kept_aside"] = str(aside)
        keep({**summary, "installation": record}, Path(aside),
             "fitted by rover-ipp calibrate-energy and kept aside: worse held out than the installed model")
        line = (f"kept the installed model {plans_with}: the new fit's {errors}; the new fit is kept aside in "
                f"{aside} (--force installs it)")
    report(f"rover-ipp {NAME}: {line}")
    return record


def run_study(segments: int = SEGMENTS, seed: int = 0, out: Path | None = None, write: bool = False,
              show_progress: bool = True, report=print, missions: int = MISSIONS, force: bool = False) -> int:
    """Calibrate, check the fit on ``missions`` aEFE missions' steps (:func:`planner_segments`),
    install it in the cache (and, with ``write``, the shipped file) if it is no worse held out
    than the models there, or with ``force``, else keep it aside (:func:`install`: one line on
    stderr), write ``out``'s files when given, and report the JSON summary. Returns 0."""
    import json
    import sys

    from tqdm import tqdm

    from ..core.energy import SHIPPED_FILE, cache_path
    from ..runs.results_io import figure_png, write_bytes_atomic, write_json_atomic

    with tqdm(total=segments, desc=NAME, unit="segment", disable=not show_progress) as bar:
        summary, drives = calibrate(segments, seed, progress=lambda: bar.update(1))
    if missions:
        from planners.energy import ENERGY_FEATURES

        with tqdm(total=missions, desc="aEFE missions", unit="mission", disable=not show_progress) as bar:
            check = planner_segments([summary["coefficients"][n] for n in ENERGY_FEATURES], missions,
                                     progress=lambda: bar.update(1))
        summary["planner_segments"] = {k: v for k, v in check.items() if k not in ("measured", "predicted")}
        drives["planner_segments"] = check
    summary["cache"] = str(cache_path())
    targets = {cache_path(): "fitted by rover-ipp calibrate-energy on this machine"}
    if write:
        targets[SHIPPED_FILE] = "fitted by rover-ipp calibrate-energy --write: the package's shipped fit"
    decision = []
    summary["installation"] = install({k: v for k, v in summary.items() if k != "cache"}, drives, targets,
                                      fallback=SHIPPED_FILE, force=force, aside=(
                                          out if out is not None else cache_path().parent) / CANDIDATE,
                                      report=decision.append)
    if out is not None:
        write_json_atomic(out / OUTPUTS[0], {"summary": summary, "segments": drives})
        write_bytes_atomic(out / OUTPUTS[1], figure_png(figure({**summary, "planner_segments": drives.get(
            "planner_segments")}, drives), dpi=130))
    report(json.dumps(summary, indent=1))
    for line in decision:
        print(line, file=sys.stderr)
    return 0


def add_arguments(parser) -> None:
    from .base import out_dir

    parser.add_argument("--segments", type=int, default=SEGMENTS, help="random segments to drive (default "
                        "%(default)s: about two minutes; the shipped fit drove 600; at least "
                        f"{SEGMENTS_PER_COEFFICIENT} training segments for each coefficient, and those held out)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the plans and terrains (default %(default)s)")
    parser.add_argument("--out", type=out_dir, default=None, help="also write every segment "
                        f"({OUTPUTS[0]}) and the predicted-against-measured figure ({OUTPUTS[1]}) into this folder")
    parser.add_argument("--write", action="store_true", help="keep the fit as the package's shipped one "
                        "(assets/energy_model.json) too")
    parser.add_argument("--force", action="store_true", help="install the fit even if its held-out p90 relative "
                        "error is worse than the installed model's on the same segments (without it such a fit is "
                        f"kept aside, in --out's {CANDIDATE} or beside the cache, and the installed model is kept)")
    parser.add_argument("--missions", type=int, default=MISSIONS, help="aEFE missions in MuJoCo (energy budget "
                        f"{MISSION_BUDGET_WH:g} Wh each, planning with the fit) whose steps check it (default "
                        "%(default)s; 0: none)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def command(args) -> int:
    from ..core.config import ConfigError
    from ..runs.results_io import ensure_writable_dir

    from planners.energy import ENERGY_FEATURES

    fewest, coefficients = min_segments(), len(ENERGY_FEATURES)
    if not fewest <= args.segments <= MAX_SEGMENTS:
        raise ConfigError(f"--segments must be from {fewest} ({SEGMENTS_PER_COEFFICIENT} training segments for each "
                          f"of the model's {coefficients} coefficients, and {held_out_count(fewest)} held out to test "
                          f"the fit) to {MAX_SEGMENTS} (each a few seconds of physics), got {args.segments}")
    if args.seed < 0:
        raise ConfigError(f"--seed must be an integer >= 0, got {args.seed}")
    if not 0 <= args.missions <= 100:
        raise ConfigError(f"--missions must be from 0 to 100 (each about 30 s), got {args.missions}")
    if args.out is not None:
        ensure_writable_dir(args.out)
    try:
        return run_study(args.segments, args.seed, args.out, args.write, not args.no_progress, missions=args.missions,
                         force=args.force)
    except TooFewSegments as err:
        raise ConfigError(str(err)) from None


STUDY = Study(NAME, HELP, configs=no_configs, run=run_study, report=None, figure=None,
              add_arguments=add_arguments, command=command)
