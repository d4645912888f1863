"""One vocabulary for every parameter of the project (no rclpy): declared once, checked once.

A parameter is a field of a frozen config dataclass declared with :func:`setting`::

    @dataclass(frozen=True)
    class CriticConfig(Validated):
        window: int = setting(60, "window size N", unit="transitions", min=2, max=100000)

Its metadata holds the description, the unit (SI or a count), the range (``min``/``max``, each
optionally exclusive) or the ``choices``, and whether a running node may change it
(``runtime``); everything else is read-only. :func:`specs_of` turns a config class into
:class:`Spec` rows with dotted names (``critic.window``), which is what a ROS node declares
(``kac_ros_common.parameters``), what a parameter file is checked against and what ``--set
NAME=VALUE`` is checked against. :func:`build` makes the frozen config from flat values and
refuses a name the class does not have, naming the nearest one; :func:`validate` (run by
every :class:`Validated` config on construction) checks types, ranges and choices.

Type and range are checked here and again by rclpy from the descriptors a node declares;
a config's own ``_extra_checks`` keeps only the cross-field rules (e.g. ``high > low``).
"""
from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping, Optional


def setting(default: Any, description: str, *, unit: str = "", min: Optional[float] = None,
            max: Optional[float] = None, min_exclusive: bool = False,
            max_exclusive: bool = False, choices: Optional[Iterable] = None,
            runtime: bool = False, source: str = "", **extra: Any):
    """A dataclass field with its declaration: the one place a parameter's default,
    description, unit, range or choices and mutability are written.

    ``source`` says where the default comes from (the paper, a measurement, a choice);
    ``extra`` keeps class-specific flags (e.g. the tunnel's ``structural``)."""
    if isinstance(default, (list, dict, set)):
        raise TypeError("mutable defaults are not allowed in frozen configs")
    md = {"description": description, "unit": unit, "min": min, "max": max,
          "min_exclusive": min_exclusive, "max_exclusive": max_exclusive,
          "runtime": runtime, "source": source, **extra}
    if choices is not None:
        md["choices"] = tuple(choices)
    return field(default=default, metadata=md)


@dataclass(frozen=True)
class Spec:
    """One declared parameter: what a node declares and a file or ``--set`` is checked against."""
    name: str
    default: Any
    description: str
    unit: str = ""
    min: Optional[float] = None
    max: Optional[float] = None
    min_exclusive: bool = False
    max_exclusive: bool = False
    choices: Optional[tuple] = None
    runtime: bool = False
    owner: str = ""            # the config class (or node) that declares it
    source: str = ""

    @property
    def read_only(self) -> bool:
        return not self.runtime

    def range_text(self) -> str:
        """The valid values, e.g. ``(0, 1]`` or ``one of ('a', 'b')`` ('' when any)."""
        if self.choices is not None:
            return f"one of {self.choices}"
        if self.min is None and self.max is None:
            return ""
        left = "(" if (self.min is None or self.min_exclusive) else "["
        right = ")" if (self.max is None or self.max_exclusive) else "]"
        lo = "-inf" if self.min is None else f"{self.min:g}"
        hi = "inf" if self.max is None else f"{self.max:g}"
        return f"{left}{lo}, {hi}{right}"

    def help(self) -> str:
        """Description with unit and range: what a ParameterDescriptor or ``--help`` shows."""
        text = self.description + (f" [{self.unit}]" if self.unit else "")
        rng = self.range_text()
        return text + (f"; {rng}" if rng else "")

    def coerce(self, value: Any) -> Any:
        """``value`` in the declared type (int for 3.0 where an int is declared, float for 3
        where a float is), or ValueError naming the parameter, its range and its meaning."""
        d = self.default
        where = f"parameter '{self.name}' = {value!r}"
        if isinstance(d, bool):
            if not isinstance(value, bool):
                raise ValueError(f"{where}: expected true or false ({self.description})")
        elif isinstance(d, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"{where}: expected an integer ({self.description})")
        elif isinstance(d, float):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"{where}: expected a number ({self.description})")
            value = float(value)
        elif isinstance(d, str):
            if not isinstance(value, str):
                raise ValueError(f"{where}: expected a string ({self.description})")
        elif isinstance(d, tuple):
            if not isinstance(value, (list, tuple)):
                raise ValueError(f"{where}: expected a list ({self.description})")
            value = tuple(value)
        self.check(value)
        return value

    def check(self, value: Any, where: str = "") -> None:
        """ValueError naming the parameter (or ``where``) if ``value`` is outside the range or
        choices."""
        where = where or f"parameter '{self.name}' = {value!r}"
        if self.choices is not None:
            if value not in self.choices:
                raise ValueError(f"{where} is invalid: must be {self.range_text()} "
                                 f"({self.description})")
            return
        if self.min is None and self.max is None:
            return
        items = value if isinstance(value, tuple) else (value,)
        for v in items:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ValueError(f"{where} is not a number: valid range {self.range_text()} "
                                 f"({self.description})")
            x = float(v)
            bad = math.isnan(x)
            if self.min is not None:
                bad |= (x <= self.min) if self.min_exclusive else (x < self.min)
            if self.max is not None:
                bad |= (x >= self.max) if self.max_exclusive else (x > self.max)
            if bad:
                raise ValueError(f"{where} is out of range: valid range {self.range_text()} "
                                 f"({self.description})")


def is_config(value: Any) -> bool:
    return dataclasses.is_dataclass(value) and not isinstance(value, type)


def _default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:   # type: ignore[misc]
        return f.default_factory()                     # type: ignore[misc]
    return dataclasses.MISSING


def specs_of(cls_or_cfg: Any, prefix: str = "", skip: Iterable[str] = ()) -> list[Spec]:
    """The :class:`Spec` of every declared field, dotted names under ``prefix``; a nested config
    contributes its own fields under its field name. Defaults are the instance's values when
    an instance is given."""
    skip = set(skip)
    out = []
    instance = cls_or_cfg if is_config(cls_or_cfg) else None
    owner = type(cls_or_cfg).__name__ if instance is not None else cls_or_cfg.__name__
    for f in dataclasses.fields(cls_or_cfg):
        if f.name in skip:
            continue
        name = f"{prefix}.{f.name}" if prefix else f.name
        value = getattr(instance, f.name) if instance is not None else _default(f)
        if is_config(value):
            out += specs_of(value, name)
            continue
        md = f.metadata
        if "description" not in md or value is None or value is dataclasses.MISSING:
            continue
        out.append(Spec(name, value, md["description"], md.get("unit", ""), md.get("min"),
                        md.get("max"), md.get("min_exclusive", False),
                        md.get("max_exclusive", False), md.get("choices"),
                        md.get("runtime", False), owner, md.get("source", "")))
    return out


def validate(cfg: Any, nested: bool = True) -> None:
    """Check every declared field of a config dataclass (recursively): type (bool, int, str as
    declared by the default; a float field takes an int), range, choices. ``nested=False``
    skips the nested :class:`Validated` configs (each checked itself when it was built)."""
    owner = type(cfg).__name__
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if is_config(value):
            if nested or not isinstance(value, Validated):
                validate(value, nested)
            continue
        if "description" not in f.metadata or value is None:
            continue
        where = f"{owner}.{f.name} = {value!r}"
        spec = Spec(f"{owner}.{f.name}", _default(f), f.metadata["description"],
                    min=f.metadata.get("min"), max=f.metadata.get("max"),
                    min_exclusive=f.metadata.get("min_exclusive", False),
                    max_exclusive=f.metadata.get("max_exclusive", False),
                    choices=f.metadata.get("choices"))
        d = spec.default
        if isinstance(d, bool) and not isinstance(value, bool):
            raise ValueError(f"{where} is not true or false ({spec.description})")
        if isinstance(d, int) and not isinstance(d, bool) and (
                isinstance(value, bool) or not isinstance(value, int)):
            raise ValueError(f"{where} is not an integer: valid range {spec.range_text()} "
                             f"({spec.description})")
        if isinstance(d, str) and not isinstance(value, str):
            raise ValueError(f"{where} is not a string ({spec.description})")
        spec.check(value, where)


class Validated:
    """Mixin for frozen config dataclasses: validated on construction (:func:`validate`, then
    the class's own cross-field ``_extra_checks``), the one check of its values: a frozen
    config cannot become invalid, so code that receives one does not check it again."""

    def __post_init__(self) -> None:  # noqa: D105
        validate(self, nested=False)
        extra = getattr(self, "_extra_checks", None)
        if extra is not None:
            extra()


def nearest(name: str, names: Iterable[str]) -> Optional[str]:
    """The declared name closest to a mistyped one (None if nothing is close)."""
    near = difflib.get_close_matches(name, sorted(names), n=1, cutoff=0.6)
    return near[0] if near else None


def unknown_names(given: Iterable[str], known: Iterable[str]) -> list[str]:
    """``'name' (did you mean 'x'?)`` for every given name that is not known, sorted."""
    known = set(known)
    out = []
    for name in sorted(set(given) - known):
        near = nearest(name, known)
        out.append(f"'{name}'" + (f" (did you mean '{near}'?)" if near else ""))
    return out


def refuse_unknown(given: Iterable[str], known: Iterable[str], where: str) -> None:
    """ValueError listing the names ``where`` does not take, each with the nearest one."""
    problems = unknown_names(given, known)
    if problems:
        raise ValueError(f"{where}: unknown parameter {', '.join(problems)}; refused rather "
                         "than ignored")


def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{'critic': {'window': 40}}`` -> ``{'critic.window': 40}`` (a parameter file's nesting
    to the dotted names nodes declare)."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out


def nest(values: Mapping[str, Any]) -> dict[str, Any]:
    """``{'critic.window': 40}`` -> ``{'critic': {'window': 40}}``: the inverse of
    :func:`flatten` (dotted names back into a parameter file's nesting)."""
    out: dict[str, Any] = {}
    for name, value in values.items():
        node = out
        *groups, leaf = name.split(".")
        for g in groups:
            node = node.setdefault(g, {})
        node[leaf] = value
    return out


def node_parameters(path, node_name: str) -> dict[str, Any]:
    """The flat ``ros__parameters`` of ``node_name`` in a ROS 2 parameter file (with the
    ``/**`` wildcard section under them, as rclpy applies it)."""
    import yaml
    from pathlib import Path
    doc = yaml.safe_load(Path(path).read_text()) or {}
    out: dict[str, Any] = {}
    for section in ("/**", node_name, "/" + node_name):
        out.update(flatten((doc.get(section) or {}).get("ros__parameters") or {}))
    return out


def build(cls, values: Mapping[str, Any], prefix: str = "", **fixed: Any):
    """The frozen config ``cls`` from flat dotted ``values`` under ``prefix`` (other names are
    ignored: they belong to other configs) and ``fixed`` keyword fields. A name under the prefix
    that ``cls`` does not declare is refused with the nearest declared one; values are coerced
    to the declared types (ROS gives 3.0 for an integer written as 3.0)."""
    head = f"{prefix}." if prefix else ""
    mine = {k[len(head):]: v for k, v in values.items() if k.startswith(head)}
    specs = {s.name[len(head):]: s for s in specs_of(cls, prefix)}   # messages: dotted names
    nested = {f.name: f for f in dataclasses.fields(cls) if is_config(_default(f))}
    refuse_unknown([head + k for k in mine if k.split(".", 1)[0] not in nested],
                   [head + k for k in specs], cls.__name__)
    kwargs: dict[str, Any] = dict(fixed)
    for name, f in nested.items():
        if name not in kwargs and any(k.startswith(name + ".") for k in mine):
            kwargs[name] = build(type(_default(f)), values, head + name)
    for key, value in mine.items():
        if "." not in key and key not in kwargs:
            kwargs[key] = specs[key].coerce(value)
    return cls(**kwargs)
