"""Registries of components: objectives, planners, worlds and fields, built-in or plug-in.

A component is a factory (a class or a function) registered under a name. Its *parameters* are
its keyword arguments that have a default and a plain type (``int``, ``float``, ``bool``,
``str``), declared once, in its signature; ``typing.Annotated[float, Param("...", gt=0)]`` adds
the help text and the bounds. From that one declaration come the CLI's ``--objective-param``
(and ``--planner-param``, ...) values, their one-line errors, the resolved parameters recorded
in each result's ``config``, and the keys an experiment file accepts::

    @OBJECTIVES.register("mine", label="Mine")
    @dataclass(frozen=True)
    class Mine:
        weight: Annotated[float, Param("weight of the variance", gt=0)] = 1.0
        ...

Third-party packages register components without importing anything here at import time,
through entry points in the groups ``rover_ipp.objectives``, ``rover_ipp.planners``,
``rover_ipp.worlds`` and ``rover_ipp.fields`` (the entry point's name is the component's name;
its object is the factory). Registries are read at use time: a component registered after
rover-ipp was imported, or installed beside it, is found. A plug-in whose entry point fails to
load (its import raises) is left out with one warning line naming it, its distribution and the
error; everything else works, and asking for it by name is a one-line error saying why.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import os
import typing
from dataclasses import dataclass

from .plugin_warnings import warn as warn_of_plugin

PLAIN_TYPES = (bool, int, float, str)
WARNED_PLUGINS_VARIABLE = "ROVER_IPP_WARNED_PLUGINS"  # GROUP:NAME,... of the broken plug-ins warned about


class ComponentError(ValueError):
    """An unknown component, a bad parameter or a plug-in that cannot load; one line."""


@dataclass(frozen=True)
class Param:
    """What a parameter means and which values it allows (``gt``/``ge``/``le`` for numbers,
    ``choices`` for strings)."""

    help: str = ""
    gt: float | None = None
    ge: float | None = None
    le: float | None = None
    choices: tuple | None = None


@dataclass(frozen=True)
class Parameter:
    """One declared parameter of a component: its name, type, default and :class:`Param`."""

    name: str
    type: type
    default: object
    spec: Param
    optional: bool = False  # None is allowed too (the setting is then off)

    def allowed(self) -> str:
        """What values are allowed, in words: ``a number > 0``, ``an integer >= 1``, ..."""
        if self.type is bool:
            return "true or false"
        if self.type is str:
            return "one of " + ", ".join(self.spec.choices) if self.spec.choices else "a string"
        what = "an integer" if self.type is int else "a finite number"
        low = self.spec.ge if self.spec.ge is not None else None
        if low is not None and self.spec.le is not None and self.spec.gt is None:
            return f"{what} from {low:g} to {self.spec.le:g}"
        bounds = [f"> {self.spec.gt:g}" if self.spec.gt is not None else "",
                  f">= {self.spec.ge:g}" if self.spec.ge is not None else "",
                  f"<= {self.spec.le:g}" if self.spec.le is not None else ""]
        return " ".join([what, " and ".join(filter(None, bounds))]).strip()

    def check(self, value, owner: str = ""):
        """``value`` as this parameter's type (an int is a float too), or ComponentError whose
        message starts with ``owner`` (e.g. ``"objective efe: "``)."""
        if value is None and self.optional:
            return None
        bad = ComponentError(f"{owner}{self.name} must be {self.allowed()}, got {value!r}")
        if self.type is bool:
            if not isinstance(value, bool):
                raise bad
            return value
        if self.type is str:
            if self.spec.choices and isinstance(value, str) and value not in self.spec.choices:
                raise ComponentError(f"{owner}unknown {self.name} {value!r}; allowed: {', '.join(self.spec.choices)}")
            if not isinstance(value, str):
                raise bad
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad
        if self.type is int and not isinstance(value, int):
            raise bad
        value = float(value) if self.type is float else value
        if not math.isfinite(value):
            raise bad
        s = self.spec
        if (s.gt is not None and not value > s.gt) or (s.ge is not None and not value >= s.ge) \
                or (s.le is not None and not value <= s.le):
            raise bad
        return value

    def parse(self, text: str, owner: str = ""):
        """A value from command-line text (``tau2=5``), checked."""
        if self.type is bool:
            lowered = text.strip().lower()
            value = {"true": True, "false": False, "1": True, "0": False}.get(lowered, text)
        elif self.type is str:
            value = text
        else:
            try:
                value = int(text) if self.type is int else float(text)
            except ValueError:
                value = text
        return self.check(value, owner)


def parameters_of(factory, context: tuple[str, ...] = ()) -> tuple[Parameter, ...]:
    """The declared parameters of ``factory``: its keyword arguments with a default and a plain
    type, in signature order, less the ``context`` arguments its registry passes itself."""
    target = factory.__init__ if inspect.isclass(factory) else factory
    try:
        hints = typing.get_type_hints(target, include_extras=True)
    except Exception:  # an annotation that does not resolve: no typed parameters from it
        hints = {}
    out = []
    for name, p in inspect.signature(factory).parameters.items():
        if name in context or p.default is inspect.Parameter.empty or p.kind not in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD):
            continue
        hint, spec = hints.get(name), Param()
        if typing.get_origin(hint) is typing.Annotated:
            hint, *extras = typing.get_args(hint)
            spec = next((e for e in extras if isinstance(e, Param)), spec)
        if hint is None and isinstance(p.default, PLAIN_TYPES):
            hint = type(p.default)
        if hint in PLAIN_TYPES:
            out.append(Parameter(name, hint, p.default, spec))
    return tuple(out)


@dataclass(frozen=True)
class ComponentSpec:
    """What a component is: its ``factory`` (a class or a function) and its ``label`` in figures
    and tables (None: the factory's ``label`` attribute, else its name). Kinds of component that
    can do more declare it as typed fields of a subclass (:class:`PlannerSpec`, and the worlds'
    :class:`rover_env.contract.WorldSpec`), as gymnasium's ``EnvSpec`` does; a plug-in's entry
    point may name such a spec instead of a bare factory."""

    factory: typing.Callable
    label: str | None = None


@dataclass(frozen=True)
class PlannerSpec(ComponentSpec):
    """A planner's declared capabilities.

    Attributes:
        needs_objective: whether it scores plans by an objective (False for a planner that
            follows its own route, like the lawnmower; its method is then named after it).
        needs_symbolic: whether it needs the objective's CasADi form
            (:class:`~planners.objectives.Objective`).
        planning_params: its ``--planning-time`` rule, ``rule(seconds, horizon, rates, params)
            -> {param: value}`` (:mod:`planners.calibration`), or None: it takes no planning
            time.
        beliefs: the beliefs (``--gp``) it plans on: both, or only ``("exact",)`` for a planner
            that reads the exact posterior's arrays (the CasADi NLP holds its Cholesky factor).
    """

    needs_objective: bool = True
    needs_symbolic: bool = False
    planning_params: typing.Callable | None = None
    beliefs: tuple[str, ...] = ("exact", "sparse")


@dataclass(frozen=True)
class Component:
    """A registered component: its kind, name and :class:`ComponentSpec` (``spec``: the factory
    and what it can do), and its parameters; a plug-in's (registered through an entry point)
    also with its ``distribution``, ``(name, version)`` of the package that ships it, which
    enters the run identity of the runs that use it (so a changed plug-in is never taken for the
    one that made a result)."""

    kind: str
    name: str
    spec: ComponentSpec
    label: str
    context: tuple[str, ...] | typing.Callable = ()
    distribution: tuple[str, str] | None = None  # a plug-in's (name, version); None: built in

    @property
    def factory(self) -> typing.Callable:
        return self.spec.factory

    @property
    def parameters(self) -> tuple[Parameter, ...]:
        return parameters_of(self.factory, self.context() if callable(self.context) else self.context)

    @property
    def owner(self) -> str:
        return f"{self.kind} {self.name}: "

    def resolve(self, params: dict | None) -> dict:
        """Every parameter's value: the defaults, overridden by ``params`` (checked)."""
        declared = {p.name: p for p in self.parameters}
        if not isinstance(params or {}, dict):
            raise ComponentError(f"{self.owner}parameters must be a table of NAME = VALUE, got {params!r}")
        params = dict(params or {})
        unknown = sorted(set(params) - set(declared))
        if unknown:
            allowed = ", ".join(declared) or "none"
            raise ComponentError(f"{self.kind} {self.name} has no parameter {unknown[0]!r}; its parameters: {allowed}")
        return {name: p.check(params[name], self.owner) if name in params else p.default
                for name, p in declared.items()}

    def build(self, params: dict | None = None, **context):
        """The component, built from its resolved parameters (and ``context``: arguments that
        are not parameters, such as a world's field and seed)."""
        return self.factory(**context, **self.resolve(params))


class Registry:
    """Named components of one kind, built-in (:meth:`register`) or from entry points.

    Args:
        kind: "objective", "planner", "world" or "field", for messages.
        group: the entry-point group of plug-ins, e.g. ``rover_ipp.objectives``.
        context: keyword arguments the caller passes every factory itself (a world's budget,
            say): not parameters; a tuple, or a function returning it (read at use).
        builtins: the modules whose import registers the built-in components; imported, in
            this order, when the registry is first read (so importing the registry is cheap).
        spec_type: the :class:`ComponentSpec` (sub)class of this kind's components: the
            capabilities :meth:`register` takes as keywords.
    """

    def __init__(self, kind: str, group: str, context=(), builtins: tuple[str, ...] = (),
                 spec_type: type = ComponentSpec):
        self.kind, self.group, self.context, self.spec_type = kind, group, context, spec_type
        self._components: dict[str, Component] = {}
        self._loaded_entry_points: set[str] = set()
        self._broken: dict[str, str] = {}  # plug-ins whose entry point failed to load: name -> why, one line
        self._scanned = False  # the installed packages' entry points read once, again on a miss
        self._builtins = builtins  # modules whose import registers the built-ins, imported on first use

    def register(self, name: str, *, label: str | None = None, factory=None, **capabilities):
        """Register ``factory`` under ``name``; as a decorator when ``factory`` is left out.
        ``label``: its name in figures and tables (default: the factory's ``label`` attribute,
        else ``name``); ``capabilities``: the fields of this registry's spec type (a planner's
        ``needs_objective``, a world's ``max_rovers``, ...). ``factory`` may also be a whole
        spec of that type."""

        def add(f):
            if not name or not isinstance(name, str) or any(c in name for c in " ,=/_"):
                raise ComponentError(f"{self.kind} name {name!r}: a non-empty name without spaces, "
                                     "commas, '=', '/' or '_' (it becomes part of file names)")
            if isinstance(f, (ComponentSpec, self.spec_type)):  # a whole spec (a plug-in's entry point)
                if capabilities or not isinstance(f, self.spec_type):
                    raise ComponentError(f"{self.kind} {name}: its spec must be one {self.spec_type.__name__}, "
                                         f"got a {type(f).__name__}{' and capabilities' if capabilities else ''}")
                spec = f
            else:
                try:
                    spec = self.spec_type(factory=f, label=label, **capabilities)
                except TypeError as err:
                    raise ComponentError(f"{self.kind} {name}: {err}") from None
            shown = label or spec.label or getattr(spec.factory, "label", None) or name
            self._components[name] = Component(self.kind, name, spec, shown, self.context)
            return f

        return add if factory is None else add(factory)

    def _load_builtins(self) -> None:
        import importlib

        while self._builtins:
            module, *self._builtins = self._builtins
            importlib.import_module(module)

    def _discover(self, again: bool = False) -> None:
        self._load_builtins()
        if self._scanned and not again:
            return
        self._scanned = True
        from importlib import metadata  # 40 ms: not for a CLI that only parses its arguments

        for ep in metadata.entry_points(group=self.group):
            if ep.name in self._loaded_entry_points:
                continue
            self._loaded_entry_points.add(ep.name)
            try:
                factory = ep.load()
            except Exception as err:  # a broken plug-in disables itself, not every command
                self._left_out(ep, err)
                continue
            if ep.name not in self._components:  # its module may have registered it on import
                try:
                    self.register(ep.name, factory=factory)
                except ComponentError as err:  # a spec of another kind: left out, as a failed import
                    self._left_out(ep, err)
                    continue
            registered = self._components[ep.name].spec
            if registered is factory or registered.factory is factory:  # the plug-in's (a built-in of that name stays)
                self._components[ep.name] = dataclasses.replace(self._components[ep.name],
                                                                distribution=entry_point_distribution(ep))

    def _left_out(self, ep, err: Exception) -> None:
        """Leave out the plug-in of entry point ``ep``, whose import raised ``err``: one warning
        line on stderr (once, also across a sweep's worker processes, which inherit the
        environment), and :meth:`get` of its name says why it is missing."""
        name, version = entry_point_distribution(ep)
        cause = (str(err).strip().splitlines() or [""])[0]
        why = f"{type(err).__name__}{': ' + cause if cause else ''}"
        if ep.name not in self._components:  # a built-in of that name stays usable
            self._broken[ep.name] = (f"plug-in {self.kind} {ep.name!r} ({name} {version}, {ep.value}) failed to "
                                     f"load: {why}")
        key = f"{self.group}:{ep.name}"
        warned = os.environ.get(WARNED_PLUGINS_VARIABLE, "")
        if key not in warned.split(","):
            os.environ[WARNED_PLUGINS_VARIABLE] = f"{warned},{key}" if warned else key
            line = (f"rover-ipp: warning: plug-in {self.kind} {ep.name!r} of {name} {version} ({ep.value}) failed "
                    f"to load and is left out: {why}")
            warn_of_plugin(line, self._broken.get(ep.name))

    def failure(self, name: str) -> str | None:
        """Why the plug-in called ``name`` is missing (its entry point failed to load; one line),
        or None."""
        self._discover()
        return None if name in self._components else self._broken.get(name)

    def loaded(self) -> list[Component]:
        """The components registered so far, without reading the built-ins or the entry points."""
        return list(self._components.values())

    def names(self) -> list[str]:
        """Every registered name: the built-ins first, then plug-ins, in registration order."""
        self._discover()
        return list(self._components)

    def get(self, name: str) -> Component:
        """The component called ``name``, or ComponentError naming the allowed ones."""
        self._load_builtins()
        if name not in self._components:
            self._discover(again=True)  # a plug-in installed since the last scan
        if name not in self._components and name in self._broken:
            raise ComponentError(self._broken[name])
        if name not in self._components:
            raise ComponentError(f"unknown {self.kind} {name!r}; allowed: {', '.join(self._components)}")
        return self._components[name]

    def __contains__(self, name) -> bool:
        self._load_builtins()
        if isinstance(name, str) and name not in self._components:
            self._discover(again=True)
        return isinstance(name, str) and name in self._components

    def __iter__(self):
        return iter(self.names())

    def label(self, name: str) -> str:
        """The label of ``name`` (``name`` itself if it is not registered here, e.g. a result
        written with a plug-in that is not installed now)."""
        try:
            return self.get(name).label
        except ComponentError:
            return name


def entry_point_distribution(ep) -> tuple[str, str]:
    """``(name, version)`` of the distribution that ships entry point ``ep``: its ``dist``, else
    the installed distribution of its module's top-level package; ``"unknown"`` for what cannot
    be found."""
    dist = getattr(ep, "dist", None)
    if dist is not None and dist.metadata["Name"]:
        return dist.metadata["Name"], dist.version
    from importlib import metadata

    owners = metadata.packages_distributions().get(ep.module.split(".")[0], [])
    for name in owners:
        try:
            return name, metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return "unknown", "unknown"


def parse_params(text: str, component: Component) -> dict:
    """``"tau2=5,kappa=0.2"`` as ``{"tau2": 5.0, "kappa": 0.2}``, each value parsed by its
    declared type; ComponentError for an unknown name, a bad value or a name given twice."""
    declared = {p.name: p for p in component.parameters}
    out, given = {}, {}
    for item in filter(None, (t.strip() for t in text.split(","))):
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ComponentError(f"{component.kind} parameters must be NAME=VALUE pairs separated by "
                                 f"commas, got {item!r}")
        if name not in declared:
            allowed = ", ".join(declared) or "none"
            raise ComponentError(f"{component.kind} {component.name} has no parameter {name!r}; "
                                 f"its parameters: {allowed}")
        if name in given:
            raise ComponentError(f"{component.owner}{name} is given twice ({given[name]} and {item}); give it once")
        given[name] = item
        out[name] = declared[name].parse(value.strip(), component.owner)
    return out
