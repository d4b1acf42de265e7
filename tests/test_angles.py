"""θ wrapping in one helper (issue 13): ``corral.geometry.angles``.

Properties of each convention (range, periodicity, idempotence, huge angles), bit-for-bit
agreement with the per-site formulas it replaced, and a grep over ``src/corral`` that no other
module wraps an angle by hand.
"""

from __future__ import annotations

import math
import re
from decimal import Decimal, localcontext
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from corral.geometry import angles
from corral.geometry.angles import (
    TWO_PI,
    offset_from,
    offset_near,
    reduce_exact,
    remainder_near,
    remainder_offset,
    unwrap,
    wrap_near,
    wrap_to,
)

SRC = Path(__file__).resolve().parents[1] / "src" / "corral"
PI = math.pi

moderate = st.floats(-1e4, 1e4, allow_nan=False, allow_infinity=False)
anyangle = st.floats(-1e17, 1e17, allow_nan=False, allow_infinity=False)
arrays = st.lists(anyangle, min_size=1, max_size=20).map(np.array)
turns = st.integers(-1000, 1000)


def same_bits(a: object, b: object) -> bool:
    """Equal as IEEE doubles, sign of zero included (and both scalars or both arrays)."""
    if isinstance(a, np.ndarray) != isinstance(b, np.ndarray):
        return False
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return x.shape == y.shape and x.tobytes() == y.tobytes()


# -------------------------------------------------------------- the formulas it replaced
# (verbatim from the sites before issue 13; see git history of each file)

def old_wrap_angle(theta, offset=0.0):  # cspace/slices.py wrap_angle
    return offset + np.mod(np.asarray(theta, float) - offset, TWO_PI)


def old_contains_t(theta, lo):  # cspace/slices.py Slice.contains_angle
    return old_wrap_angle(np.asarray(theta, float) - lo)


def old_policy_t(theta, lo):  # policy.py _slice_mask, certify.py
    return np.mod(theta - lo, TWO_PI)


def old_policy_t_scalar(theta, lo):  # policy.py _slices_holding, certify.py
    return (theta - lo) % TWO_PI


def old_field_z(S, mid):  # control/feedback.py, policy.py (arrays)
    return mid + np.mod(S - mid + np.pi, TWO_PI) - np.pi


def old_field_z_scalar(th, mid):  # policy.py Policy.velocity
    return mid + ((th - mid + math.pi) % TWO_PI) - math.pi


def old_slice_offset(off):  # certify.py
    return -math.pi + ((off + math.pi) % TWO_PI)


def old_off(th, mid):  # verify.py, certify.py (before np.abs)
    return np.mod(th - mid + math.pi, TWO_PI) - math.pi


def old_goal_theta(g, mid):  # certify.py, control/feedback.py, sim/hybrid.py
    return mid + math.remainder(g - mid, TWO_PI)


def old_angle_diff(a, b):  # verify.py _angle_diff (after reduce_angles)
    ra, rb = np.array([a, b])
    return math.remainder(float(ra - rb), TWO_PI)


def old_reduce_angles(theta):  # verify.py reduce_angles
    th = np.asarray(theta, dtype=float)
    return np.arctan2(np.sin(th), np.cos(th))


def old_frame_d(d):  # robots/frame.py
    return np.angle(np.exp(1j * d))


@settings(max_examples=300, deadline=None)
@given(arrays, anyangle)
def test_agrees_bit_for_bit_with_the_array_formulas_it_replaced(th, ref):
    assert same_bits(wrap_to(th, ref), old_wrap_angle(th, ref))
    assert same_bits(offset_from(th, ref), old_contains_t(th, ref))
    assert same_bits(offset_from(th, ref), old_policy_t(th, ref))
    th2, ref2 = th[:, None], th[None, :]
    assert same_bits(offset_from(th2, ref2), old_policy_t(th2, ref2))
    assert same_bits(wrap_near(th, ref), old_field_z(th, ref))
    assert same_bits(wrap_near(th, th[::-1]), old_field_z(th, th[::-1]))
    assert same_bits(offset_near(th, ref), old_off(th, ref))
    assert same_bits(reduce_exact(th), old_reduce_angles(th))
    # robots/frame.py compared only |d| with tol.angle: equal values (np.angle(np.exp(−0j))
    # is +0, atan2(sin −0, cos −0) is −0; the sign of zero is the one difference)
    assert np.array_equal(reduce_exact(th), old_frame_d(th))
    assert same_bits(unwrap(th), np.unwrap(th))
    assert same_bits(remainder_near(th, ref),
                     np.array([old_goal_theta(float(t), ref) for t in th]))


@settings(max_examples=500, deadline=None)
@given(anyangle, anyangle)
def test_agrees_bit_for_bit_with_the_scalar_formulas_it_replaced(th, ref):
    assert same_bits(offset_from(th, ref), old_policy_t_scalar(th, ref))
    assert same_bits(wrap_near(th, ref), old_field_z_scalar(th, ref))
    # NumPy scalars take the general path (np.float64 is a float, not type float): same bits
    f64 = np.float64
    assert same_bits(offset_from(f64(th), ref), float(old_policy_t(f64(th), ref)))
    assert same_bits(wrap_near(th, f64(ref)), float(old_field_z(th, f64(ref))))
    assert same_bits(offset_near(f64(th), ref), float(old_off(f64(th), ref)))
    assert same_bits(offset_near(th), old_slice_offset(th))
    assert same_bits(remainder_near(th, ref), old_goal_theta(th, ref))
    assert same_bits(remainder_near(np.float64(th), ref), old_goal_theta(np.float64(th), ref))
    a, b = old_reduce_angles(np.array([th, ref]))
    assert same_bits(remainder_offset(float(a), float(b)), old_angle_diff(a, b))
    # 0-d NumPy in, 0-d NumPy out, as np.mod gave
    assert same_bits(wrap_to(np.asarray(th), ref), old_wrap_angle(th, ref))


@settings(max_examples=300, deadline=None)
@given(anyangle, anyangle)
def test_ranges(th, ref):
    # [0, 2π) and [−π, π) but for rounding: a tiny negative θ − ref gives exactly fl(2π)
    assert 0.0 <= offset_from(th, ref) <= TWO_PI
    assert -PI <= offset_near(th, ref) <= PI
    assert -PI <= remainder_offset(th, ref) <= PI
    assert -PI < float(reduce_exact(th)) <= PI
    lo = max(-1e4, min(1e4, ref))  # the sums round at |ref| ≫ 2π: a moderate reference
    eps = 4 * math.ulp(abs(lo) + TWO_PI)
    assert lo - eps <= wrap_to(th, lo) <= lo + TWO_PI + eps
    assert lo - PI - eps <= wrap_near(th, lo) <= lo + PI + eps
    assert lo - PI - eps <= remainder_near(th, lo) <= lo + PI + eps


def _turn_apart(a: float, b: float) -> float:
    """How far a and b are from differing by a whole number of turns (rad)."""
    return abs(math.remainder(a - b, TWO_PI))


@settings(max_examples=300, deadline=None)
@given(moderate, moderate, turns)
def test_periodic_and_a_whole_number_of_turns_from_theta(th, ref, k):
    eps = 1e-11 * (1 + abs(th) + abs(ref) + abs(k))
    shifted = th + k * TWO_PI
    for f in (offset_from, offset_near, remainder_offset):
        assert _turn_apart(f(shifted, ref), f(th, ref)) <= eps
        assert _turn_apart(f(th, ref), th - ref) <= eps
    for f in (wrap_to, wrap_near, remainder_near):
        assert _turn_apart(f(shifted, ref), f(th, ref)) <= eps
        assert _turn_apart(f(th, ref), th) <= eps
    assert _turn_apart(float(reduce_exact(shifted)), float(reduce_exact(th))) <= eps


@settings(max_examples=300, deadline=None)
@given(anyangle, moderate)
def test_idempotent(th, ref):
    # exact where the result is already reduced
    once = offset_from(th)
    assert offset_from(once) == once or (once == TWO_PI and offset_from(once) == 0.0)
    assert remainder_offset(remainder_offset(th)) == remainder_offset(th)
    # a wrapped angle wraps to itself up to the rounding of the sums
    eps = 4 * math.ulp(abs(ref) + TWO_PI)
    for f in (wrap_to, wrap_near, remainder_near):
        once = f(th, ref)
        assert abs(f(once, ref) - once) <= eps or abs(abs(f(once, ref) - once) - TWO_PI) <= eps
    r = float(reduce_exact(th))
    assert abs(float(reduce_exact(r)) - r) <= 4 * math.ulp(PI)


_PI_50 = Decimal("3.14159265358979323846264338327950288419716939937510582097494459")


def _exact_reduce(theta: float) -> float:
    """θ reduced to (−π, π] with a 60-digit π (θ is an exact binary fraction)."""
    with localcontext() as ctx:
        ctx.prec = 80
        t = Decimal(theta)
        r = t - 2 * _PI_50 * (t / (2 * _PI_50)).to_integral_value()
        return float(r)


@pytest.mark.parametrize("theta", [1e17, -1e17, 3.7e16, 123456789.123, 2.0**60, 1e10 + 0.5])
def test_huge_angles_reduce_exactly(theta):
    want = _exact_reduce(theta)
    got = float(reduce_exact(theta))
    assert abs(math.remainder(got - want, TWO_PI)) <= 1e-15
    # the mod-based conventions are off by θ/2π·(2π − fl(2π)): that is why reduce_exact exists
    # (its tolerance is the verifier's reading of θ); they stay in range all the same
    assert -PI <= offset_near(theta) <= PI and 0.0 <= offset_from(theta) <= TWO_PI


def test_mod_is_visibly_inexact_at_1e17():
    assert abs(math.remainder(offset_near(1e17) - _exact_reduce(1e17), TWO_PI)) > 1e-3


def test_scalars_in_floats_out_arrays_in_arrays_out():
    for f in (offset_from, offset_near, wrap_to, wrap_near, remainder_offset, remainder_near):
        assert type(f(1.0, 0.5)) is float
        assert type(f(3, 1)) is float
        out = f(np.array([1.0, 7.0]), 0.5)
        assert isinstance(out, np.ndarray) and out.shape == (2,) and out.dtype == np.float64
    assert reduce_exact([1.0, 9.0]).shape == (2,)
    assert remainder_near(PI, 0.0) == PI and remainder_near(-PI, 0.0) == -PI  # closed range
    assert offset_near(PI) == -PI and wrap_near(PI, 0.0) == -PI  # half-open range


# ------------------------------------------------------------------------ the grep test
#: Hand-made angle wrapping; the helper module is the one place allowed to do it.
WRAP_PATTERNS = re.compile(
    r"np\.mod\(|np\.remainder\(|np\.fmod\(|math\.remainder\(|math\.fmod\("
    r"|%\s*_?TWO_PI\b|%\s*\(?\s*2(\.0)?\s*\*\s*(np|math)\.pi|%\s*math\.tau"
    r"|np\.angle\(\s*np\.exp\(|arctan2\(\s*np\.sin\(|math\.atan2\(\s*math\.sin\(|np\.unwrap\(")


def wrap_sites(root: Path) -> list[str]:
    allowed = {root / "geometry" / "angles.py"}
    out = []
    for path in sorted(root.rglob("*.py")):
        if path in allowed:
            continue
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            code = line.split("#", 1)[0]
            if WRAP_PATTERNS.search(code):
                out.append(f"{path.relative_to(root)}:{n}: {line.strip()}")
    return out


def test_no_module_but_the_helper_wraps_an_angle():
    bad = wrap_sites(SRC)
    assert not bad, "angle wrapping outside corral.geometry.angles:\n" + "\n".join(bad)


def test_the_grep_catches_the_old_forms(tmp_path):
    (tmp_path / "geometry").mkdir()
    (tmp_path / "geometry" / "angles.py").write_text("x = np.mod(t, TWO_PI)\n")
    (tmp_path / "m.py").write_text(
        "a = np.mod(t - lo, TWO_PI)\nb = (t - lo) % TWO_PI\nc = math.remainder(t, TWO_PI)\n"
        "d = np.angle(np.exp(1j * t))\ne = np.arctan2(np.sin(t), np.cos(t))\n"
        "f = np.unwrap(t)\ng = t % (2 * math.pi)\nh = k % q  # an index, fine\n")
    assert [s.split(":")[1] for s in wrap_sites(tmp_path)] == [str(i) for i in range(1, 8)]


def test_the_helper_is_numpy_only():
    src = (SRC / "geometry" / "angles.py").read_text(encoding="utf-8")
    imports = set(re.findall(r"^(?:from|import) (\w+)", src, re.M))
    assert imports <= {"__future__", "math", "typing", "numpy"}, imports
    assert angles.__all__ == sorted(angles.__all__)
