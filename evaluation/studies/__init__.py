"""Studies: each one module behind one small interface (:class:`.base.Study`): the horizon
study (:mod:`.horizons`), the team study (:mod:`.fleet`), sensitivity (:mod:`.sensitivity`),
DE against CasADi (:mod:`.compare`), the benchmarks (:mod:`.bench`) and the check against
BoTorch (:mod:`.botorch_check`).

A new study is one more module here holding ``STUDY = Study(...)``: :func:`all_studies` finds
it, ``rover-ipp`` registers its command and ``rover-ipp plot`` rewrites its report, with
nothing else to edit. Importing this package imports nothing: ``rover-ipp`` lists the studies
of :data:`LISTED` without importing them (so that ``--help`` answers at once), and imports a
study's module when its command runs.
"""

from __future__ import annotations

# module -> (its rover-ipp command, the command's one-line help), or None for a study without
# a command: what rover-ipp lists without importing a study, and the name and help of the
# module's STUDY (Study(*LISTED[module], ...)). tests/test_studies_interface.py checks it
# against every module's STUDY. A new study module may be missing here: it is imported to be
# listed (it works; its row here only spares that import).
LISTED = {
    "bench": ("bench", "speed figures as JSON (medians)"),
    "benchmark": ("benchmark", "every method on the field suite's held-out fields (and the tuning of aEFE and EFE "
                               "on its train fields, and teams): normalised scores, ranks with bootstrap intervals, "
                               "the Pareto front and the claims audit; writes benchmark.md"),
    "botorch_check": None,
    "compare": ("compare-planners", "DE, casadi and de+casadi on the identical beliefs of DE episodes' planning "
                                    "cycles"),
    "energy": ("calibrate-energy", "fit the energy model to MuJoCo drives on the procedural terrain (least squares "
                                   "over a few hundred segments), report its held-out error per segment and keep it "
                                   "in the cache"),
    "fleet": ("fleet", "the team study: aEFE with 1, 2 and 4 rovers sharing one belief and budget, teammates' "
                       "fantasies on and off; writes fleet.md"),
    "horizons": ("horizons", "the horizon study: DE, casadi and de+casadi at n = 2, 3, 5, 8 via-points, at default "
                             "settings and at equal planning time; writes horizons.md"),
    "rover_calibration": ("calibrate-rover", "measure the MuJoCo Husky's skid-steer figures (chi, yaw rate, top "
                                             "speed, power on the flat and a 15 degree slope) beside the published "
                                             "ones"),
    "sensitivity": ("sensitivity", "aEFE, EFE, EI and MI x seeds under the paper's settings and under each open "
                                   "choice changed, one sweep a variant in OUT/<variant>"),
    "slope_limits": ("slope-limits", "drive the MuJoCo Husky up, down and across 10-50 degree slopes and park on them: "
                                     "where it slides, stalls or tips, beside the friction, servo and tipping limits "
                                     "computed by hand"),
    "terrain_energy": ("energy", "the energy study: aEFE and EFE on the crater terrain with one battery, EFE per metre "
                                 "against EFE per Wh with and without the slope limit, kinematic and MuJoCo; writes "
                                 "energy.md"),
}
NOT_STUDIES = ("base", "bench_worlds")  # the package's modules that hold no study


def study_modules() -> list[str]:
    """The names of the package's modules that may hold a study (all but :data:`NOT_STUDIES`):
    each ``NAME.py`` and ``NAME/__init__.py`` in the package's folders (``__path__``), sorted.
    None is imported (the folders are listed as ``pkgutil.iter_modules`` would, without its
    imports: ``rover-ipp --help`` lists them)."""
    import os

    names = set()
    for folder in __path__:
        for entry in os.scandir(folder) if os.path.isdir(folder) else ():
            name, _, suffix = entry.name.partition(".")
            if name.isidentifier() and (suffix == "py" and entry.is_file() or not suffix and entry.is_dir()
                                        and os.path.isfile(os.path.join(entry.path, "__init__.py"))):
                names.add(name)
    return sorted(names - {"__init__", *NOT_STUDIES})


def study_of(module: str):
    """The ``STUDY`` of module ``module`` of the package (imported), or None if it holds none;
    TypeError if its ``STUDY`` is not a :class:`~.base.Study`."""
    import importlib

    from .base import Study

    study = getattr(importlib.import_module(f"{__name__}.{module}"), "STUDY", None)
    if study is not None and not isinstance(study, Study):
        raise TypeError(f"{__name__}.{module}.STUDY is a {type(study).__name__}, not a Study")
    return study


def all_studies() -> list:
    """Every :class:`~.base.Study` of the package, in the order of its modules' names: the
    ``STUDY`` of each module that holds one (each module imported)."""
    return [study for module in study_modules() if (study := study_of(module)) is not None]


def study_commands() -> dict[str, tuple[str, str]]:
    """``command -> (module, help)`` of every study that has a ``rover-ipp`` command, in the
    order of the modules' names: a module of :data:`LISTED` is not imported, another is."""
    out = {}
    for module in study_modules():
        if module in LISTED:
            if LISTED[module] is not None:
                command, text = LISTED[module]
                out[command] = (module, text)
        elif (study := study_of(module)) is not None and study.command is not None:
            out[study.name] = (module, study.help)
    return out
