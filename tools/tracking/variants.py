"""Named controller variants: overrides on top of a scenario, for comparisons."""

from __future__ import annotations

VARIANTS: dict[str, tuple[str, ...]] = {
    "paper": (),
    "fixed-gains": ("controller.adaptive=false",),
    "gradient-sign": ("controller.gain_sign='gradient'",),
    "commanded-gain-input": ("controller.gain_input='commanded'",),
    "eta-observer": ("controller.observer_input='eta'",),
    "boundary-layer": ("controller.switching='tanh'",),
    "finite-difference": ("controller.velocity_estimator='finite_difference'",),
    "no-feedforward": ("controller.estimator_feedforward=false",),
    "printed-law": ("controller.torque_law='printed'",),
}


def variant_overrides(name: str) -> tuple[str, ...]:
    """Overrides of variant ``name``; ValueError naming the known ones otherwise."""
    try:
        return VARIANTS[name]
    except KeyError:
        raise ValueError(f"unknown variant {name!r}; known: {', '.join(VARIANTS)}, all") from None
