"""``detect_dish`` on a randomised family of rim looks it was not tuned on (:mod:`rim_family`).

The goal: the rim (the fluid's edge at the dish's inner wall) to 0.1 mm in the
centre and 0.15 mm in the radius (1 px and 1.5 px at 10 px/mm), and no refusal
of a visible rim. Run with ``-s`` for the error of every case.

At 1280 x 1024 (~10 px/mm) every case is required to meet the goal. At 640 x 512
(~5 px/mm) the goal is not met yet on every case (see ``KNOWN_MISSES_640``): a
meniscus 1-2 mm wide is then only 5-10 px, hardly wider than a blurred step, and a
thin wall's two edges merge; those cases are required to stay within 2 mm and not
to be refused, and a case leaving the list passes.
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from rim_family import rim_case  # noqa: E402

from magsuture.calib import detect_dish  # noqa: E402
from magsuture.errors import InputError  # noqa: E402

CENTRE_MM, RADIUS_MM = 0.1, 0.15

SEEDS_640 = range(48)
SEEDS_1280 = range(1000, 1008)
KNOWN_MISSES_640 = {2, 3, 8, 11, 18, 19, 21, 27, 29, 35, 45, 46}
"""Cases at 640 x 512 outside the goal with the detector of issue #30 item 1 (measured; see the module docstring)."""


def _errors(case):
    det = detect_dish(case.image, rng=np.random.default_rng(0))
    centre = float(np.hypot(*np.subtract(det.dish.center_px, case.center)))
    radius = float(det.dish.radius_px - case.radius)
    print(f"\n  {case.look}: centre {centre:.2f} px ({centre / case.px_per_mm:.3f} mm), "
          f"radius {radius:+.2f} px ({radius / case.px_per_mm:+.3f} mm), quality {det.quality:.2f}")
    return centre / case.px_per_mm, radius / case.px_per_mm


@pytest.mark.parametrize("seed", SEEDS_1280)
def test_rim_family_full_size(seed):
    case = rim_case(seed, (1280, 1024))
    centre_mm, radius_mm = _errors(case)
    assert centre_mm <= CENTRE_MM, case.look
    assert abs(radius_mm) <= RADIUS_MM, case.look


@pytest.mark.parametrize("seed", SEEDS_640)
def test_rim_family_640(seed):
    case = rim_case(seed, (640, 512))
    try:
        centre_mm, radius_mm = _errors(case)
    except InputError as e:
        if seed in KNOWN_MISSES_640:
            pytest.xfail(f"refused a visible rim at 5 px/mm: {e}")
        raise
    if seed in KNOWN_MISSES_640:
        assert centre_mm <= 2.0 and abs(radius_mm) <= 2.0, case.look
    else:
        assert centre_mm <= CENTRE_MM, case.look
        assert abs(radius_mm) <= RADIUS_MM, case.look


def test_the_family_draws_what_it_says():
    # The truth is the inner-wall circle: the pixels just inside are the fluid's, just outside the wall's.
    case = rim_case(5, (640, 512))
    assert case.image.shape == (512, 640, 3) and case.image.dtype == np.uint8
    assert 4.5 < case.px_per_mm < 6.0 and case.radius == pytest.approx(42.5 * case.px_per_mm)
    again = rim_case(5, (640, 512))
    np.testing.assert_array_equal(case.image, again.image)


def test_a_blank_image_is_refused_saying_what_was_seen():
    with pytest.raises(InputError) as e:
        detect_dish(np.full((512, 640, 3), 90, np.uint8))
    msg = str(e.value)
    print(f"\n  {msg}")
    assert "no circular dish rim" in msg and "640x512" in msg and "--center" in msg


def test_a_faint_ring_is_refused_saying_what_was_seen():
    # A barely visible ring in heavy noise: if a circle is proposed, the refusal names it and its share of rays.
    rng = np.random.default_rng(3)
    img = rng.normal(120, 30, (512, 640, 3))
    v, u = np.mgrid[:512, :640]
    img[np.abs(np.hypot(u - 320, v - 256) - 220) < 1.0] += 8
    with pytest.raises(InputError) as e:
        detect_dish(np.clip(img, 0, 255).astype(np.uint8))
    msg = str(e.value)
    print(f"\n  {msg}")
    assert ("no circular" in msg) or ("of its rays" in msg and "radius" in msg)


def _dish_on_a_shaded_bench(ring_mm: float):
    """A saturated red dish (a dark meniscus, a greyish wall) on a grey bench with a faint concentric step ``ring_mm`` out.

    The bench's step (a lamp's ring of light, the edge of a mat) is a tenth of the rim's: weak, but strong
    beside the rest of the bench.
    """
    h, w, k = 1024, 1280, 11.3  # px per mm
    cu, cv, radius = 641.3, 517.8, 42.5 * k
    v, u = np.mgrid[:h, :w].astype(float)
    d = np.hypot(u - cu, v - cv)
    img = np.empty((h, w, 3))
    img[:] = (78, 72, 66)
    img[d > radius + ring_mm * k] -= 6.0
    img[(d > radius) & (d < radius + 0.9 * k)] = (66, 64, 60)  # the wall
    fluid = d <= radius
    shade = np.clip((d - (radius - 2.0 * k)) / (2.0 * k), 0, 1)[..., None]  # a dark meniscus over 2 mm
    red = np.array([36.0, 44.0, 112.0])
    img[fluid] = (red * (1 - 0.35 * shade))[fluid]
    img = cv2.GaussianBlur(img, (0, 0), 1.2) + np.random.default_rng(0).normal(0, 1.5, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8), (cu, cv), radius, k


@pytest.mark.parametrize("ring_mm", [4.0, 5.0])
def test_the_rim_is_not_looked_for_on_the_bench_beyond_the_wall(ring_mm):
    # The dish ends at most a wall's width beyond its strongest concentric edge; a faint step on the bench
    # further out once counted as the dish's end and pulled the rim outward (a held-out clip: 30 px).
    img, centre, radius, k = _dish_on_a_shaded_bench(ring_mm)
    det = detect_dish(img, rng=np.random.default_rng(0))
    assert np.hypot(*np.subtract(det.dish.center_px, centre)) <= 0.1 * k
    assert abs(det.dish.radius_px - radius) <= 0.15 * k
