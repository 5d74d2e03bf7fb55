"""A campaign's `require:` criteria: their grammar, its checks, and what a criterion computes from
the metrics of a run and of its variants' twins (bridge.tools.campaign.summary judges the rows).

    CRITERION  := [MISSION ':'] LEFT OP NUMBER        OP: <=, <, >=, >
    LEFT       := EXPR | AGG '(' EXPR ')'             AGG: pNN (a percentile), mean, median, min, max
    EXPR       := TERM | TERM '-' TERM | TERM '/' TERM | 'abs' '(' TERM ('-' | '/') TERM ')'
    TERM       := REF | 'abs' '(' REF ')'
    REF        := [VARIANT '.'] [('leg' | 'wp') N '.'] METRIC

`legN.` and `wpN.` name the heading leg or the waypoint that is the mission's item N, by the item
numbers of the mission report (autopilot.mission.item_number): `leg2.` is item 2, a heading leg.

`settling_time_0p5pct_s - settling_time_2pct_s <= 3` holds for a run when it holds for each of
its heading legs, both metrics of the same leg; `step_90: p95(settling_time_2pct_s) <= 27.6` pools
the legs of the runs of one base mission only; `p95(rudder_total_variation_deg /
ideal.rudder_total_variation_deg) <= 1.5` pairs each leg of each run with the same leg of the
same case flown as the variant `ideal` (the campaign's `variants:`). A criterion may also be given
as a one-key mapping, `{step_90: 'p95(settling_time_2pct_s) <= 27.6'}` (what YAML makes of an
unquoted `- step_90: p95(...) <= 27.6`).

Arithmetic follows IEEE 754 (a settling time that never came is +inf, so `inf - 12.3` is +inf and
fails `<= 3`), and a value that is undefined (inf − inf, 0/0) counts as the worst there can be:
+inf for a criterion `<`/`<=`, −inf for `>`/`>=`. A metric a leg does not have (None: no step, no
estimate, a twin that did not run) leaves that leg unjudged.

The text is parsed by Python's own expression parser (`ast`, mode "eval") and the tree kept to the
grammar above; every problem is one ConfigError line naming the file, `require[i]`, the criterion
and what is allowed.
"""

from __future__ import annotations

import ast
import difflib
import math
import re
from dataclasses import dataclass
from typing import Any, Callable, Iterator, Mapping, Sequence, Union

from bridge.files.config import ConfigError, _show

OPS = {ast.LtE: "<=", ast.Lt: "<", ast.GtE: ">=", ast.Gt: ">"}
AGGREGATES = ("mean", "median", "min", "max")  # and pNN
MAX_TEXT = 400  # a criterion is one line: a longer text is refused before it is parsed
_PERCENTILE = re.compile(r"^p(\d+)(?:_(\d+))?$")  # p95, p99_5 (written p99.5: see _python)
_SCOPE = re.compile(r"^(leg|wp)(\d+)$")
VARIANT_NAME = re.compile(r"^(?!(?:leg|wp)[0-9]+$)[A-Za-z_][A-Za-z0-9_]*$")  # not a scope: ideal.leg2.x
FORMS = ("expected 'METRIC OP NUMBER' or 'AGG(METRIC) OP NUMBER' with OP one of <=, <, >=, > and AGG pNN, mean, "
         "median, min or max (METRIC may be a difference or a ratio of two metrics, a - b or a / b, and "
         "VARIANT.METRIC a variant's), e.g. 'p95(rudder_total_variation_deg) <= 9'")

# a metric's unit from its name's suffix: a difference needs one unit on both sides
_UNITS = (("_pct", "%"), ("_dps", "°/s"), ("_deg", "°"), ("_s", "s"), ("_m", "m"), ("_share", ""),
          ("_3sigma", ""))
_UNITLESS = ("reached", "estimate_nis_heading", "estimate_nis_yaw_rate", "estimate_nis_velocity")


def unit_of(metric: str) -> str | None:
    """The unit of a metric as its name says it ("" for a fraction or a 0/1; None: not known)."""
    if metric in _UNITLESS:
        return ""
    return next((unit for suffix, unit in _UNITS if metric.endswith(suffix)), None)


# ---- the expression tree ------------------------------------------------------------------------


@dataclass(frozen=True)
class Ref:
    """One metric of one leg or waypoint (scope "leg2": the heading leg that is item 2; or None: each
    in turn) of the case's own run (variant None) or of its twin flown as a variant."""

    metric: str
    variant: str | None = None
    scope: str | None = None

    def refs(self) -> Iterator["Ref"]:
        yield self

    def value(self, fetch: Callable[["Ref"], float | None]) -> float | None:
        return fetch(self)

    def __str__(self) -> str:
        return ".".join(p for p in (self.variant, self.scope, self.metric) if p)


@dataclass(frozen=True)
class Abs:
    arg: "Expr"

    def refs(self) -> Iterator[Ref]:
        yield from self.arg.refs()

    def value(self, fetch) -> float | None:
        v = self.arg.value(fetch)
        return None if v is None else abs(v)

    def __str__(self) -> str:
        return f"abs({self.arg})"


@dataclass(frozen=True)
class Binary:
    op: str  # "-" or "/"
    left: "Expr"
    right: "Expr"

    def refs(self) -> Iterator[Ref]:
        yield from self.left.refs()
        yield from self.right.refs()

    def value(self, fetch) -> float | None:
        a, b = self.left.value(fetch), self.right.value(fetch)
        if a is None or b is None:
            return None
        if self.op == "-":
            return a - b  # inf - inf is nan
        if b == 0.0:  # IEEE: x/0 is ±inf, 0/0 nan (Python raises instead)
            return math.nan if a == 0.0 or math.isnan(a) else math.copysign(math.inf, a) * math.copysign(1.0, b)
        return a / b  # inf/inf is nan

    def __str__(self) -> str:
        return f"{self.left} {self.op} {self.right}"


Expr = Union[Ref, Abs, Binary]


@dataclass(frozen=True)
class Criterion:
    text: str  # as the file gives it, a mission's prefixed: "step_90: p95(settling_time_2pct_s) <= 27.6"
    expr: Expr
    family: str  # "leg" or "wp": what its metrics are of
    op: str
    threshold: float
    aggregate: str | None = None  # None: every run; "p95", "p99.5", "mean", "median", "min", "max"
    mission: str | None = None  # None: every base mission's runs

    @property
    def per_run(self) -> bool:
        return self.aggregate is None

    @property
    def quantile(self) -> float | None:
        if self.aggregate and self.aggregate.startswith("p"):
            return float(self.aggregate[1:]) / 100.0
        return {"median": 0.5}.get(self.aggregate or "")

    def holds(self, x: float) -> bool:
        t = self.threshold
        return {"<=": x <= t, "<": x < t, ">=": x >= t, ">": x > t}[self.op]

    @property
    def worse_is_higher(self) -> bool:
        return self.op in ("<=", "<")

    # what a plain criterion (one metric of the case's own run, or its magnitude) is of: the plots draw it
    @property
    def _plain(self) -> Ref | None:
        inner = self.expr.arg if isinstance(self.expr, Abs) else self.expr
        return inner if isinstance(inner, Ref) and inner.variant is None else None

    @property
    def metric(self) -> str | None:
        """The metric of a plain criterion; None for a difference, a ratio or a variant's metric."""
        return self._plain.metric if self._plain else None

    @property
    def scope(self) -> str | None:
        """The leg or waypoint every metric of it names ("leg2": item 2), or None."""
        scopes = {r.scope for r in self.expr.refs()}
        return scopes.pop() if len(scopes) == 1 else None

    @property
    def absolute(self) -> bool:
        return isinstance(self.expr, Abs) and self._plain is not None

    @property
    def expression(self) -> bool:
        """Whether it computes with its metrics (a difference, a ratio, a variant's metric)."""
        return self._plain is None

    @property
    def variants(self) -> tuple[str, ...]:
        """The variants it reads, in order of appearance."""
        return tuple(dict.fromkeys(r.variant for r in self.expr.refs() if r.variant))

    def applies_to(self, row: Mapping[str, Any]) -> bool:
        return self.mission is None or row.get("mission") == self.mission

    def values(self, fetch: Callable[[str | None, str], float | None], prefixes: Sequence[str]) -> list[float]:
        """Its values for one case: `fetch(variant, column)` gives a metric of the case's run
        (variant None) or of a twin ("leg2.rudder_max_deg"; None if there is none), `prefixes` the
        legs (or waypoints) a criterion without a scope takes in turn. An undefined value is the
        worst there can be."""
        every = [r.scope for r in self.expr.refs()]
        worst = math.inf if self.worse_is_higher else -math.inf
        out = []
        for prefix in ([None] if all(every) else prefixes):
            v = self.expr.value(lambda r: fetch(r.variant, f"{r.scope or prefix}.{r.metric}"))
            if v is not None:
                out.append(worst if math.isnan(v) else v)
        return out


# ---- parsing ------------------------------------------------------------------------------------


class _Bad(Exception):
    """A problem with a criterion, as the end of its one-line message."""


def item_numbers(per_base) -> tuple[int, ...]:
    """The item numbers of a kind (heading legs, waypoints) in any of the base missions, in order."""
    return tuple(sorted({n for numbers in per_base for n in numbers}))


def parse_criteria(data: Any, source: str, metrics: Mapping[str, Sequence[str]],
                   missions: Mapping[str, tuple[Sequence[int], Sequence[int]]],
                   variants: Sequence[str] = ()) -> list[Criterion]:
    """`require:` as Criterion objects. `metrics`: the metric names by family ({"leg": LEG_KEYS,
    "wp": WAYPOINT_KEYS}); `missions`: each base mission's name with the item numbers of its
    (heading legs, waypoints) (a scope leg3 names the heading leg that is item 3); `variants`: the
    names of the campaign's variants."""
    if not isinstance(data, list):
        raise ConfigError(f"{source}: require: {_show(data)} is not allowed; expected a list of criteria such as "
                          "'settling_time_2pct_s <= 14' or 'p95(rudder_total_variation_deg) <= 9'")
    out = []
    for i, item in enumerate(data):
        where = f"require[{i}]"
        mission, text = _split(item, source, where, missions)
        shown = text if mission is None else f"{mission}: {text}"
        try:
            out.append(_parse(text, mission, shown, metrics, missions, variants))
        except _Bad as e:
            raise ConfigError(f"{source}: {where}: {_shown(shown)}{e}") from None
    return out


def _split(item: Any, source: str, where: str, missions: Mapping) -> tuple[str | None, str]:
    """(its mission or None, the criterion's text) of a `require:` entry."""
    if isinstance(item, dict):
        if len(item) != 1 or not all(isinstance(k, str) and isinstance(v, str) for k, v in item.items()):
            raise ConfigError(f"{source}: {where}: {_show(item)} is not allowed; expected a criterion, or one "
                              "mission's as {MISSION: CRITERION}, e.g. {step_90: 'p95(settling_time_2pct_s) <= 27.6'}")
        (mission, text), = item.items()
    elif isinstance(item, str):
        mission, colon, text = item.rpartition(":")  # a criterion has no colon; a mission's name may
        if not colon:
            mission, text = None, item
    else:
        raise ConfigError(f"{source}: {where}: {_show(item)} is not allowed; expected a criterion as text, "
                          "e.g. 'settling_time_2pct_s <= 14', or 'MISSION: CRITERION'")
    text = text.strip()
    if mission is not None:
        mission = mission.strip()
        if mission not in missions:
            near = difflib.get_close_matches(mission, list(missions), n=1)
            hint = f" (did you mean '{near[0]}'?)" if near else ""
            raise ConfigError(f"{source}: {where}: {_shown(f'{mission}: {text}')}: unknown mission {_show(mission)}"
                              f"{hint}; the campaign's missions: " + ", ".join(missions))
    return mission, text


def _shown(text: str) -> str:
    """A criterion in a message: whole, unless it is too long to be one (a hostile file's)."""
    return repr(text) if len(text) <= MAX_TEXT + 40 else _show(text)


def _python(text: str) -> str:
    """The criterion as a Python expression: p99.5(...) -> p99_5(...)."""
    return re.sub(r"\bp(\d+)\.(\d+)(\s*\()", r"p\1_\2\3", text)


def _parse(text: str, mission: str | None, shown: str, metrics, missions, variants) -> Criterion:
    if len(text) > MAX_TEXT:
        raise _Bad(f" is not a criterion (longer than {MAX_TEXT} characters); {FORMS}")
    try:
        tree = ast.parse(_python(text), mode="eval").body
    except (SyntaxError, ValueError, RecursionError, MemoryError):
        raise _Bad(f" is not a criterion; {FORMS}") from None
    if not isinstance(tree, ast.Compare) or len(tree.ops) != 1:
        raise _Bad(f" is not a criterion (expected one comparison); {FORMS}")
    op = OPS.get(type(tree.ops[0]))
    if op is None:
        other = {ast.Eq: "==", ast.NotEq: "!=", ast.Is: "is", ast.IsNot: "is not", ast.In: "in", ast.NotIn: "not in"}
        raise _Bad(f" is not a criterion ({other[type(tree.ops[0])]!r} is not one of <=, <, >=, >); {FORMS}")
    if _is_number(tree.left) and not _is_number(tree.comparators[0]):
        raise _Bad(f" is not a criterion (the number goes after the comparison, as in 'overshoot_pct <= 2'); {FORMS}")
    threshold = _number(tree.comparators[0], text)
    left = tree.left
    aggregate = None
    if isinstance(left, ast.Call) and isinstance(left.func, ast.Name) and _aggregate(left.func.id):
        aggregate = _aggregate(left.func.id)
        if len(left.args) != 1 or left.keywords:
            raise _Bad(f": {aggregate}(...) takes one expression")
        left = left.args[0]
    expr = _expr(left, text, top=True)
    refs = list(expr.refs())
    family = _check_refs(refs, mission, metrics, missions, variants)
    if isinstance(expr, Abs) and isinstance(expr.arg, Binary):
        _check_binary(expr.arg)
    elif isinstance(expr, Binary):
        _check_binary(expr)
    return Criterion(shown, expr, family, op, threshold, aggregate, mission)


def _src(text: str, node: ast.AST) -> str:
    """A node as the criterion wrote it (p99.5, not _python's p99_5)."""
    seg = ast.get_source_segment(_python(text), node) or ast.unparse(node)
    return repr(re.sub(r"\bp(\d+)_(\d+)(\s*\()", r"p\1.\2\3", seg))


def _aggregate(name: str) -> str | None:
    if name in AGGREGATES:
        return name
    m = _PERCENTILE.match(name)
    if not m:
        return None
    q = f"{m.group(1)}.{m.group(2)}" if m.group(2) else m.group(1)
    if not 0.0 <= float(q) <= 100.0:
        raise _Bad(f": p{q}: expected a percentile p0 to p100")
    return f"p{q}"


def _is_number(node: ast.AST) -> bool:
    if isinstance(node, ast.UnaryOp):
        node = node.operand
    return isinstance(node, ast.Constant)


def _number(node: ast.AST, text: str) -> float:
    sign = 1.0
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        sign = -1.0 if isinstance(node.op, ast.USub) else 1.0
        node = node.operand
    if (isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool)
            and math.isfinite(node.value)):
        return sign * float(node.value)
    raise _Bad(f" is not a criterion (after the comparison {_src(text, node)} is not a finite number); {FORMS}")


def _expr(node: ast.AST, text: str, top: bool = False) -> Expr:
    """A criterion's expression: a metric, abs() of one, and at the top one difference or ratio."""
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
        name = node.func.id
        if name == "abs":
            if len(node.args) != 1 or node.keywords:
                raise _Bad(": abs(...) takes one expression")
            return Abs(_expr(node.args[0], text, top))
        if _aggregate(name):
            raise _Bad(f": {_src(text, node)}: an aggregate goes around the whole left-hand side, as in "
                       f"{_aggregate(name)}(a - b) <= 3, and not within it (a difference or ratio of two aggregates is not a "
                       "criterion)")
        raise _Bad(f": unknown function {name!r}; expected abs(...), or an aggregate (pNN, mean, median, min, max) "
                   "around the whole left-hand side")
    if isinstance(node, ast.BinOp):
        symbol = {ast.Sub: "-", ast.Div: "/"}.get(type(node.op))
        if symbol is None:
            raise _Bad(f": {_src(text, node)}: expected a difference (-) or a ratio (/) of two metrics")
        if not top:
            raise _Bad(f": {_src(text, node)}: one difference or ratio of two metrics at most")
        return Binary(symbol, _expr(node.left, text), _expr(node.right, text))
    if isinstance(node, (ast.Name, ast.Attribute)):
        return _ref(node, text)
    if _is_number(node):
        raise _Bad(f": {_src(text, node)} is a number where a metric is expected; a difference or a ratio is of two "
                   "metrics, and a criterion compares it with one number after OP")
    raise _Bad(f" is not a criterion ({_src(text, node)} is not allowed there); {FORMS}")


def _ref(node: ast.AST, text: str) -> Ref:
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if not isinstance(node, ast.Name):
        raise _Bad(f" is not a criterion ({_src(text, node)} is not a metric); {FORMS}")
    parts.append(node.id)
    *head, metric = reversed(parts)
    scope = head.pop() if head and _SCOPE.match(head[-1]) else None
    variant = head.pop(0) if head else None
    if head or (variant and _SCOPE.match(variant)):
        raise _Bad(f": {'.'.join(reversed(parts))!r}: expected [VARIANT.][legN.|wpN.]METRIC, e.g. "
                   "ideal.leg2.rudder_total_variation_deg")
    return Ref(metric, variant, scope)


def _check_refs(refs: list[Ref], mission: str | None, metrics, missions, variants) -> str:
    """Every metric and variant known, one kind (legs or waypoints), and the legs or waypoints
    named there to name: the criterion's family."""
    known = [(fam, k) for fam, keys in metrics.items() for k in keys]
    families = []
    for r in refs:
        fams = [fam for fam, k in known if k == r.metric]
        if not fams:
            near = difflib.get_close_matches(r.metric, [k for _, k in known], n=1)
            hint = f" (did you mean '{near[0]}'?)" if near else ""
            raise _Bad(f": unknown metric {r.metric!r}{hint}; allowed: " + ", ".join(k for _, k in known))
        families.append(fams[0])
        if r.variant is not None and r.variant not in variants:
            if not variants:
                raise _Bad(f": {str(r)!r}: no variant {r.variant!r}; the campaign declares none (variants: names "
                           "each one, with the keys it changes)")
            near = difflib.get_close_matches(r.variant, list(variants), n=1)
            hint = f" (did you mean '{near[0]}'?)" if near else ""
            raise _Bad(f": {str(r)!r}: unknown variant {r.variant!r}{hint}; the campaign's variants: "
                       + ", ".join(variants))
    family = families[0]
    if any(f != family for f in families):
        a, b = refs[0], refs[families.index(next(f for f in families if f != family))]
        raise _Bad(f": {a.metric} is a metric of {_what(family)} and {b.metric} of {_what(_other(family))}; a "
                   "criterion is of one kind")
    scoped = [r.scope is not None for r in refs]
    if any(scoped) and not all(scoped):
        raise _Bad(": name the leg or waypoint (leg2.) of every metric or of none (none: each in turn)")
    bases = [missions[mission]] if mission else list(missions.values())
    numbers = item_numbers(b[0 if family == "leg" else 1] for b in bases)
    whose = f"the mission {mission!r} has" if mission else "the missions have"
    kind = "heading leg" if family == "leg" else "waypoint"
    for r in refs:
        if r.scope:
            sfam, n = _SCOPE.match(r.scope).groups()
            if sfam != family:
                raise _Bad(f": {r.metric} is a metric of {_what(family)}; expected {family}N.{r.metric}")
            if numbers and int(n) not in numbers:
                which = f"not a {kind} of the mission {mission!r}" if mission else f"no mission's {kind}"
                raise _Bad(f": {r.scope}: item {int(n)} is {which} (N is the item's number); expected one of "
                           + ", ".join(f"{family}{k}" for k in numbers))
    if not numbers:
        raise _Bad(f": {refs[0].metric} is a metric of {_what(family)}, and {whose} none")
    return family


def _check_binary(b: Binary) -> None:
    """A difference or a ratio that means something: two different operands, and a difference of
    two quantities of one unit."""
    left, right = b.left, b.right
    if left == right:
        raise _Bad(f": {b} is always {'0' if b.op == '-' else '1'}; compare two different metrics, or one metric "
                   "with a variant's (ideal.METRIC)")
    if b.op == "-":
        (la,), (ra,) = ([r.metric for r in left.refs()], [r.metric for r in right.refs()])
        ul, ur = unit_of(la), unit_of(ra)
        if la != ra and (ul is None or ur is None or ul != ur):
            raise _Bad(f": a difference of {_with_unit(la, ul)} and {_with_unit(ra, ur)} means nothing; a difference "
                       "needs one unit on both sides (a ratio, /, takes any two)")


def _with_unit(metric: str, unit: str | None) -> str:
    return metric if unit is None else f"{metric} ({unit or 'a fraction'})"


def _what(family: str) -> str:
    return "heading legs" if family == "leg" else "waypoints"


def _other(family: str) -> str:
    return "wp" if family == "leg" else "leg"
