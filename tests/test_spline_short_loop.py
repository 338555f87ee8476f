"""The periodic spline's system for the shortest closed loop the reference accepts: waypoints
A, B, A (already closed: nothing appended), two intervals, two unknowns. Each row's neighbours
before and after are then the same unknown, so its coefficient is the sum h_prev + h_next — a
mutant that overwrote instead of adding survived the longer loops (mutation_notes.md)."""

import pytest

from controller.reference import WaypointSpline, _spline_second_derivatives


@pytest.mark.parametrize(("knots", "values", "expected"), [
    # h0 = h1 = 1, values 0, 1, 0. Periodic rows h_{i-1}M_{i-1} + 2(h_{i-1}+h_i)M_i + h_iM_{i+1}
    # = 6(Δ_i − Δ_{i−1}) with M_{i−1} = M_{i+1} (two unknowns): 4M0 + 2M1 = 12, 2M0 + 4M1 = −12
    ((0.0, 1.0, 2.0), (0.0, 1.0, 0.0), (6.0, -6.0, 6.0)),
    # h0 = 1, h1 = 2: 6M0 + 3M1 = 6(1 + 1/2) = 9, 3M0 + 6M1 = 6(−1/2 − 1) = −9
    ((0.0, 1.0, 3.0), (0.0, 1.0, 0.0), (3.0, -3.0, 3.0)),
])
def test_the_two_interval_loop_is_solved_by_hand(knots, values, expected):
    assert _spline_second_derivatives(list(knots), list(values), True) == pytest.approx(expected, abs=1e-12)


def test_the_two_interval_loop_is_accepted_as_such():
    s = WaypointSpline([(0.0, 0.0), (1.0, 0.0), (0.0, 0.0)], 0.5, closed=True)
    assert s.knots == [0.0, 2.0, 4.0]
    assert s.mx == pytest.approx([6.0 / 4.0, -6.0 / 4.0, 6.0 / 4.0])   # the case above with h = 2: M ∝ 1/h²
    assert s.my == pytest.approx([0.0, 0.0, 0.0])
