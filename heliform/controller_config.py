"""Controller parameters from TOML: the reference table, overrides merged on top, validated.

The reference set lives in ``heliform/data/controller.toml`` (shared: the world reads its
loop rates to know when the controllers need a state); a scenario or a fleet file
overrides any field through a table of the same shape (merged key by key). Every value is
checked on load (theory 10 item 9) and an error names the field and its line. The result
is a :class:`heliform.controller.ControllerConfig`.
"""

from __future__ import annotations

import copy
from importlib import resources
from typing import Any

from heliform.config import ConfigError, Table
from heliform.controller import (
    NEIGHBOUR_TICKS,
    VARIANTS,
    ControllerConfig,
    NftsmGains,
    ObserverGains,
    PidGains,
    Rates,
    RbfNetwork,
    Saturation,
)

__all__ = ["controller_tree", "load_controller_config", "merge", "parse_controller"]


def merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """Deep-merge ``override`` into a copy of ``base`` (tables merge, values replace)."""
    out = copy.deepcopy(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _reference_text() -> str:
    return (resources.files("heliform") / "data" / "controller.toml").read_text(encoding="utf-8")


def _nftsm(t: Table) -> NftsmGains:
    keys = ("c1", "c2", "gamma1", "gamma2", "k1", "k2", "rho")
    t.reject_unknown(set(keys))
    values = {k: t.number(k) for k in keys}
    try:
        return NftsmGains(**values)
    except ValueError as exc:
        field = str(exc).split()[1]
        raise t.error(field if field in t else keys[0], str(exc)) from None


def _observer(t: Table) -> ObserverGains:
    keys = ("k1", "k2", "k3", "k4", "Gamma", "sigma_W", "gamma_rho", "sigma_rho")
    adaptive = {"adapt_rate": 0.0, "adapt_leak": 0.0, "adapt_band": 0.01, "adapt_max": 1.0}  # theory 5.7: off
    t.reject_unknown({*keys, *adaptive, "multivariable"})
    values: dict[str, Any] = {k: t.number(k) for k in keys}
    values.update({k: t.number(k, default) for k, default in adaptive.items()})
    values["multivariable"] = t.boolean("multivariable", default=True)
    try:
        return ObserverGains(**values)
    except ValueError as exc:
        field = str(exc).split()[1]
        raise t.error(field if field in t else "k1", str(exc)) from None


def _rbf(t: Table) -> RbfNetwork:
    t.reject_unknown({"nodes", "low", "high", "width"})
    low = t.number("low")
    return RbfNetwork(
        nodes=t.integer("nodes", ge=1), low=low, high=t.number("high", ge=low), width=t.number("width", gt=0.0)
    )


def parse_controller(root: Table, variant: str = "fmnndo") -> ControllerConfig:
    """Validate a complete controller table (reference merged with overrides)."""
    if variant not in VARIANTS:
        choices = ", ".join(VARIANTS)
        raise ConfigError(root.source, None, "controller", f"unknown variant {variant!r} (one of {choices})")
    root.reject_unknown({"rates", "neighbours", "outer", "inner", "filter", "pid", "variant"})
    nb = root.table("neighbours")
    nb.reject_unknown({"tick"})
    neighbour_tick = nb.string("tick", choices=NEIGHBOUR_TICKS)
    r = root.table("rates")
    r.reject_unknown({"inner_hz", "outer_hz", "filter_hz"})
    rates = Rates(r.number("inner_hz", gt=0.0), r.number("outer_hz", gt=0.0), r.number("filter_hz", gt=0.0))
    for key, hz in (("inner_hz", rates.inner_hz), ("outer_hz", rates.outer_hz), ("filter_hz", rates.filter_hz)):
        if abs(1e6 / hz - round(1e6 / hz)) > 1e-6:
            raise r.error(key, f"= {hz}: the period must be a whole number of microseconds")
    outer, inner = root.table("outer"), root.table("inner")
    outer.reject_unknown({"nftsm", "observer", "rbf", "saturation"})
    inner.reject_unknown({"nftsm", "observer", "rbf"})
    s = outer.table("saturation")
    s.reject_unknown({"xy_max_g", "z_min_g", "z_max_g", "tilt_max_rad"})
    z_min = s.number("z_min_g", lt=0.0)
    saturation = Saturation(
        s.number("xy_max_g", gt=0.0),
        z_min,
        s.number("z_max_g", lt=0.0, gt=z_min),
        s.number("tilt_max_rad", gt=0.0, lt=1.5),
    )
    f = root.table("filter")
    f.reject_unknown({"L", "scale_max"})
    L = f.vector("L", length=3)
    if min(L) <= 0:
        raise f.error("L", f"= {L}: bounds must be > 0")
    scale_max = f.number("scale_max", 1.0, ge=1.0)  # theory 5.7: 1 = a static bound
    p = root.table("pid")
    p.reject_unknown({"kp", "ki", "kd", "integrator_limit_mps2", "attitude_p", "rate_p", "rate_i_over_p"})
    pid = PidGains(
        p.number("kp", ge=0.0),
        p.number("ki", ge=0.0),
        p.number("kd", ge=0.0),
        p.number("integrator_limit_mps2", ge=0.0),
        tuple(p.vector("attitude_p", 3)), tuple(p.vector("rate_p", 3)), p.number("rate_i_over_p", ge=0.0),  # type: ignore[arg-type]
    )
    outer_observer = _observer(outer.table("observer"))
    inner_observer = _observer(inner.table("observer"))
    if variant == "no-nn":
        outer_observer = _replace(outer_observer, Gamma=0.0)
        inner_observer = _replace(inner_observer, Gamma=0.0)
    outer_rbf = _rbf(outer.table("rbf"))
    inner_rbf = _rbf(inner.table("rbf"))
    return ControllerConfig(
        rates=rates,
        outer_nftsm=_nftsm(outer.table("nftsm")),
        outer_observer=outer_observer,
        outer_rbf=outer_rbf,
        saturation=saturation,
        inner_nftsm=_nftsm(inner.table("nftsm")),
        inner_observer=inner_observer,
        inner_rbf=inner_rbf,
        filter_L=(L[0], L[1], L[2]),
        filter_scale_max=scale_max,
        pid=pid,
        variant=variant,
        neighbour_tick=neighbour_tick,
    )


def _replace(gains: ObserverGains, **changes: Any) -> ObserverGains:
    from dataclasses import replace

    return replace(gains, **changes)


def controller_tree(override: Table | None = None) -> dict[str, Any]:
    """The reference table with ``override`` merged on top, as plain data (no validation)."""
    reference = Table.from_text(_reference_text(), source="heliform/data/controller.toml")
    if override is None:
        return dict(reference.data)
    return merge(dict(reference.data), {k: v for k, v in override.data.items() if k != "variant"})


def load_controller_config(
    override: Table | None = None, variant: str | None = None
) -> ControllerConfig:
    """The reference parameters, with an optional override table merged on top.

    Parameters
    ----------
    override : Table, optional
        A table of the same shape as ``heliform/data/controller.toml`` (e.g. a scenario's ``[controller]``);
        its positions are used in error messages.
    variant : str, optional
        Controller variant; defaults to the override's ``variant`` field or ``fmnndo``.
    """
    reference = Table.from_text(_reference_text(), source="heliform/data/controller.toml")
    if override is None:
        return parse_controller(reference, variant or "fmnndo")
    chosen = variant or override.string("variant", default="fmnndo", choices=VARIANTS)
    data = merge(dict(reference.data), {k: v for k, v in override.data.items() if k != "variant"})
    # Fields from the override keep their file positions, the rest point at the reference.
    lines = {f"{k}": v for k, v in reference.lines.items()}
    prefix = override.path + "." if override.path else ""
    for key, line in override.lines.items():
        if key.startswith(prefix):
            lines[key[len(prefix):]] = line
    return parse_controller(Table(data, override.source, lines), chosen)
