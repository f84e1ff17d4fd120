"""The method registry: one declaration per estimator, everything else derived from it.

Each estimator class is registered once with :func:`register` (its name, its kind --
``online``: each sample answered at once, ``lagged``: answered a fixed time late as the data
stream in, ``offline``: needs the whole recording --, the transitions it accepts, its
default particle count, whether it uses a posture prior, a one-line summary, and a frozen
settings dataclass whose fields are its options with their defaults).  ``METHODS``, the
CLI's choices and help, ``limbkin methods`` and docs/choosing-a-method.md are all read
from here, as the ``particles`` library registers its resampling schemes with a decorator
and Stone Soup components declare their properties.

The estimator modules register themselves when :mod:`limbkin.estimators` is imported
(``import limbkin`` does), so this module imports none of them.

Options are checked against the settings: an unknown option, or one that belongs to other
methods, is an :class:`~limbkin.errors.InputError` naming the option and the method.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable

from .errors import InputError

KINDS = ("online", "lagged", "offline")
#: ``layout`` keeps the layout's own transition; the others are the built-in regime models
#: (:data:`limbkin.model.regimes.BUILTIN`)
TRANSITIONS = ("layout", "human", "human-reverting", "human-adl", "human-adl-reverting")
#: the transitions without velocity reversion (for methods that cannot carry it)
CONSTANT_ACCELERATION = tuple(t for t in TRANSITIONS if not t.endswith("-reverting"))


@dataclass(frozen=True)
class MethodInfo:
    """What the registry knows of one method (see the module doc)."""

    name: str
    kind: str
    factory: Callable
    settings: type
    transitions: tuple
    default_particles: int | None
    posture: bool
    summary: str
    paper: str

    @property
    def options(self) -> tuple[str, ...]:
        """The option names the method accepts (its settings' fields)."""
        return tuple(f.name for f in dataclasses.fields(self.settings))

    @property
    def defaults(self) -> dict:
        """Each option's default."""
        return {f.name: f.default for f in dataclasses.fields(self.settings)}

    def build_settings(self, options: dict):
        """The method's settings with ``options`` applied; an unknown or inapplicable option
        is an InputError naming it, the method and (if any) the methods that take it."""
        for key in options:
            if key not in self.options:
                takers = [m.name for m in METHODS.values() if key in m.options]
                why = (f"it is an option of {', '.join(takers)}" if takers
                       else "no method has it")
                accepted = ", ".join(self.options) or "none"
                raise InputError(f"method '{self.name}' has no option '{key}' ({why}; "
                                 f"{self.name}'s options: {accepted})")
        return self.settings(**options)

    def make(self, model, *, n_particles: int | None = None, seed: int = 0, x0=None, **options):
        """The estimator object for ``model``, with ``options`` checked and applied."""
        settings = self.build_settings(options)
        kw = dataclasses.asdict(settings)
        if self.default_particles is not None:
            n = self.default_particles if n_particles is None else int(n_particles)
            return self.factory(model, n, seed=seed, x0=x0, **kw)
        if n_particles is not None:
            raise InputError(f"method '{self.name}' has no particles (--particles applies to "
                             f"{', '.join(m.name for m in METHODS.values() if m.default_particles)})")
        return self.factory(model, seed=seed, x0=x0, **kw)


#: every registered method by name, in registration order
METHODS: dict[str, MethodInfo] = {}


def register(name: str, *, kind: str, settings: type, summary: str,
             transitions: tuple = TRANSITIONS, particles: int | None = None,
             posture: bool = False, paper: str = "beyond"):
    """Class (or factory) decorator: declare an estimator as method ``name``.

    ``settings`` is a frozen dataclass whose fields are the method's options and defaults;
    the factory is called as ``factory(model, [n_particles,] seed=, x0=, **settings)``.
    ``particles``: the default particle count (None: the method has no particles).
    """
    if kind not in KINDS:
        raise ValueError(f"register({name!r}): kind must be one of {KINDS}")
    if not (dataclasses.is_dataclass(settings) and settings.__dataclass_params__.frozen):
        raise ValueError(f"register({name!r}): settings must be a frozen dataclass")
    if name in METHODS:
        raise ValueError(f"register({name!r}): registered twice")

    def deco(factory):
        METHODS[name] = MethodInfo(name, kind, factory, settings, tuple(transitions),
                                   particles, posture, summary, paper)
        return factory
    return deco


def method_info(name: str) -> MethodInfo:
    """The registry entry of ``name`` (case-insensitive); an InputError listing the methods
    for an unknown one."""
    info = METHODS.get(str(name).lower())
    if info is None:
        raise InputError(f"unknown method '{name}': expected one of {', '.join(METHODS)}")
    return info


def names(kind: str | None = None, *, posture: bool | None = None) -> tuple[str, ...]:
    """Registered method names, optionally of one kind or by posture-prior use."""
    return tuple(m.name for m in METHODS.values()
                 if (kind is None or m.kind == kind) and (posture is None or m.posture == posture))


def method_table() -> str:
    """The registry as a plain-text table (``limbkin methods``)."""
    rows = [("method", "kind", "transitions", "particles", "posture", "when to use it")]
    for m in METHODS.values():
        rows.append((m.name, m.kind, ", ".join(m.transitions),
                     "-" if m.default_particles is None else str(m.default_particles),
                     "yes" if m.posture else "-", m.summary))
    w = [max(len(r[i]) for r in rows) for i in range(5)]
    lines = ["  ".join(c.ljust(w[i]) for i, c in enumerate(r[:5])) + "  " + r[5] for r in rows]
    lines.insert(1, "-" * min(120, len(lines[0])))
    opts = [f"{m.name}: " + (", ".join(f"{k}={v!r}" for k, v in m.defaults.items()) or "no options")
            for m in METHODS.values()]
    return "\n".join(lines + ["", "options and their defaults:"] + ["  " + o for o in opts])


def settings_for(name: str, options: dict):
    """The settings of registered method ``name`` with ``options`` applied (checked as
    :meth:`MethodInfo.build_settings` does), for estimators that take ``**options``."""
    return METHODS[name].build_settings(options)
