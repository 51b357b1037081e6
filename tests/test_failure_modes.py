"""How an episode ended (:mod:`vcnode.evaluate.failure_modes`), on angle traces whose story is known."""

import numpy as np

from vcnode.evaluate.control import success_cadm, success_strict
from vcnode.evaluate.failure_modes import MODES, episode_modes, first_exit_over_the_top, mode_fractions

T = 201


def swing(peak_side: float, t0: int, t1: int) -> np.ndarray:
    """θ(t) hanging down, then a visit to the region between t0 and t1 from side ``peak_side``."""
    th = np.full(T, np.pi - 0.1)
    th[t0:t1] = 0.5 * peak_side
    return th


def modes_of(thetas: list[np.ndarray], start_step: int = 30) -> list[str]:
    th = np.stack(thetas)
    return list(episode_modes(th, success_cadm(th), success_strict(th, np.zeros_like(th)), start_step))


def test_each_mode_is_told_apart():
    held = np.zeros(T)
    held_off = np.full(T, 0.3)  # in the region throughout, never within 0.1 rad
    over = swing(+1, 60, 70)
    over[70:] = -(np.pi - 0.1)  # left on the other side
    back = swing(+1, 60, 70)  # left on the side it came from (+)
    back[59] = 2.0
    late = swing(+1, 150, T)  # caught, but for 51 states only
    never = np.full(T, np.pi - 0.1)
    got = modes_of([held, held_off, over, back, late, never])
    assert got == ["held", "held_off", "over_the_top", "fell_back", "late", "never_up"]


def test_the_first_controlled_attempt_decides_and_excitation_visits_do_not_count():
    # first attempt falls back, the second passes over: fell back
    th = np.full(T, 2.5)
    th[50:55] = 0.5
    th[55:80] = 2.5
    th[80:85] = [0.9, 0.4, 0.0, -0.4, -0.9]
    th[85:] = -2.5
    assert modes_of([th]) == ["fell_back"]
    assert first_exit_over_the_top(th, 60) is True  # from step 60 on only the second visit counts
    # a visit that ended during the excitation is not the controller's
    ex = np.full(T, 2.5)
    ex[5:10] = 0.5
    assert first_exit_over_the_top(ex, 30) is None and modes_of([ex]) == ["never_up"]
    # a visit in progress when control starts counts, with the side it came from
    cont = np.full(T, -2.5)
    cont[25:35] = np.linspace(0.9, -0.9, 10)
    cont[:25] = 2.5
    assert modes_of([cont]) == ["over_the_top"]


def test_fractions_cover_every_mode_and_sum_to_one():
    fr = mode_fractions(np.array(["held", "held", "fell_back", "never_up"]))
    assert list(fr) == list(MODES) and abs(sum(fr.values()) - 1) < 1e-12
    assert fr["held"] == 0.5 and fr["over_the_top"] == 0.0
