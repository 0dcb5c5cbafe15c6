"""A4 at the exact infimum: mu(delta_0) - mu_res = -dmu e^(-delta_0/d_c) far below the rounding
of mu_res (issue #22, item 3).

With mu_min declared equal to mu_res, A4 holds exactly (the infimum of mu over slips >= delta_0
is mu_res, approached as x1 -> inf) for every delta_0/d_c, however small the remaining drop.
An enclosure of mu(delta_0) subtracted from mu_res is 2^-256 of mu_res wide and reaches below
it once delta_0/d_c passes about 180; the infimum is proved when the weakening part is
enclosed on its own (a ball of positive products) and mu_res added afterwards.
"""

from fractions import Fraction
from pathlib import Path

import mpmath
import pytest
from flint import arb

from passivity_cert import load_parameters
from passivity_cert.checks.sector import check_mu_min, friction_bounds
from passivity_cert.cli import main
from passivity_cert.model.friction import SlipWeakening
from passivity_cert.verify.enclosure import lower, point, precision, upper

DATA = Path(__file__).parent / "data"
FILE = DATA / "a4_exact_infimum_underflow.toml"


def test_a4_exact_infimum_file_certifies_via_the_cli(capsys):
    code = main(["check", str(FILE)])
    out, err = capsys.readouterr()
    assert code == 0 and err == "", out
    assert "CERTIFIED: 20/20 checks pass" in out


@pytest.mark.parametrize("ratio", [1.0, 50.0, 180.0, 200.0, 400.0, 1000.0])
def test_a4_mu_min_equal_to_mu_res_is_proved_at_every_start_slip(ratio):
    params = load_parameters(FILE, overrides={"friction.initial_slip": 0.1 * ratio})
    check = check_mu_min(params)
    assert check.passed, check.detail
    # the enclosure of the infimum is mu_res A exactly, with no rounding below it
    lo, hi = check.values["tightest_mu_min_enclosure"]
    assert lo == 0.5 and hi == 0.5


def test_a4_declared_just_above_the_exact_infimum_is_refused():
    params = load_parameters(FILE, overrides={"control.mu_min": 0.5000000000000001})
    check = check_mu_min(params)
    assert not check.passed and "not proved <=" in check.detail


@pytest.mark.parametrize(("delta0", "gain", "stress"), [
    (20.0, 1.0, 0.0), (20.0, 0.0, 3.0e6), (0.0, 1.0, 0.0), (0.05, 1.0e7, 2.0e6),
    (1.0, 3.0, 5.0e6), (30.0, 2.0, 1.0e6)])
def test_margin_infimum_encloses_a_50_digit_oracle(delta0, gain, stress):
    """inf over x1 > 0 of gain mu(delta_0 + x1) - stress drop(x1)/x1 against mpmath at 50
    digits: a scan of x1, refined at an interior minimum, and both limits.  The scan's minimum
    is >= the infimum (the enclosure's lower end must lie below it) and equals it to far more
    digits than a float holds (the upper end must not lie below it)."""
    mpmath.mp.dps = 50
    mu_res, dmu, d_c = mpmath.mpf("0.5"), mpmath.mpf("-0.1"), mpmath.mpf("0.1")
    d0, g, s = mpmath.mpf(delta0), mpmath.mpf(gain), mpmath.mpf(stress)

    def f(x1):
        mu = mu_res - dmu * mpmath.exp(-(d0 + x1) / d_c)
        drop = dmu * mpmath.exp(-d0 / d_c) * mpmath.expm1(-x1 / d_c)
        return g * mu - s * drop / x1

    grid = [mpmath.mpf(10) ** (k / mpmath.mpf(8)) for k in range(-80, 40)]
    k = min(range(len(grid)), key=lambda i: f(grid[i]))
    if 0 < k < len(grid) - 1:                        # refine an interior minimum
        grid.append(mpmath.findroot(lambda x: mpmath.diff(f, x), grid[k]))
    at_zero = g * (mu_res - dmu * mpmath.exp(-d0 / d_c)) + s * dmu * mpmath.exp(-d0 / d_c) / d_c
    scan = min([f(x) for x in grid if x > 0] + [g * mu_res, at_zero])   # both limits
    with precision():
        prm = {"mu_res": point(0.5), "dmu": point(-0.1), "d_c": point(0.1)}
        inf = SlipWeakening.margin_infimum(prm, point(delta0), point(gain), point(stress))
        assert inf.value.lower() <= arb(mpmath.nstr(scan, 45))
    assert lower(inf.value) <= float(scan)
    # the scan's (refined) minimum is the infimum to far more digits than a float has
    assert upper(inf.value) >= float(scan) - 1e-12 * max(1.0, abs(float(scan)))


def test_tightest_mu_min_of_the_file_is_mu_res_exactly():
    """The tightest mu_min's enclosure is the single rational 1/2 = mu_res A (no rounding
    around it), so mu_min = mu_res is compared exactly."""
    params = load_parameters(FILE)
    b = friction_bounds(params)
    ball = b.tight_mu_min_ball
    assert Fraction(lower(ball)) == Fraction(upper(ball)) == Fraction(1, 2)
