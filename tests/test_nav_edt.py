"""The local costmap's distance transform (``ocu_server.nav.edt_kernels``) gives the values of
the plain Felzenszwalb transform (``kernels.squared_edt``, which ``test_nav_kernels`` checks
against scipy) and of scipy exactly; its inflation those of the numpy ``inflate_sq``."""

from __future__ import annotations

import numpy as np
from nav_testlib import box_map
from scipy import ndimage

from ocu_server.nav import edt_kernels, kernels
from ocu_server.nav.costmap import SQ_FAR, StaticCostmap, _cost_table, inflate_sq


def _scipy_sq(mask: np.ndarray) -> np.ndarray:
    d = ndimage.distance_transform_edt(~mask)
    return np.rint(d * d).astype(np.int64)


def _masks(rng: np.random.Generator, n: int, hi: int = 70) -> list[np.ndarray]:
    """Random masks of every density, with the row shapes the row pass special-cases:
    plateaus (walls along the rows), runs, single rows / columns, no obstacle."""
    out = []
    for it in range(n):
        h, w = (int(x) for x in rng.integers(1, hi, 2))
        mask = rng.random((h, w)) < rng.choice([0.0, 0.002, 0.02, 0.2, 0.7, 0.98])
        kind = it % 5
        if kind == 1:  # walls along rows and columns (plateaus of the column distance)
            for _ in range(int(rng.integers(1, 4))):
                mask[int(rng.integers(h)), int(rng.integers(w)):] = True
                mask[int(rng.integers(h)):, int(rng.integers(w))] = True
        elif kind == 2:  # boxes
            for _ in range(int(rng.integers(1, 4))):
                y, x = int(rng.integers(h)), int(rng.integers(w))
                mask[y:y + int(rng.integers(1, 9)), x:x + int(rng.integers(1, 9))] = True
        elif kind == 3:  # a staircase (ascending / descending column distances)
            for j in range(w):
                mask[min(h - 1, (j * int(rng.integers(1, 3))) % max(h, 1)), j] = True
        out.append(mask)
    return out


def test_squared_edt_equals_the_previous_transform_and_scipy() -> None:
    rng = np.random.default_rng(11)
    for mask in _masks(rng, 1500):
        got = edt_kernels.squared_edt(mask)
        assert got.dtype == np.int32 and got.shape == mask.shape
        assert np.array_equal(got, kernels.squared_edt(mask))
        if mask.any():
            assert np.array_equal(got, _scipy_sq(mask))
        else:
            assert (got == SQ_FAR).all()


def test_squared_edt_on_windows_of_a_maze() -> None:
    """160 x 160 windows of a maze-like static map (walls along both axes, partly off the
    map), with laser-like marks scattered beside the walls."""
    world = box_map(10.0, 8.0, [(1.5, 0.0, 1.6, 5.6), (3.0, 1.4, 3.1, 8.0), (2.2, 1.0, 2.5, 1.3),
                                (0.0, 6.0, 2.5, 6.1), (4.0, 3.0, 10.0, 3.1), (6.0, 5.0, 6.5, 5.5),
                                (7.5, 0.0, 7.6, 2.0)])
    lethal = StaticCostmap.from_map(world).lethal_mask
    assert lethal is not None
    rng = np.random.default_rng(4)
    padded = np.zeros((lethal.shape[0] + 320, lethal.shape[1] + 320), dtype=np.bool_)
    padded[160:-160, 160:-160] = lethal
    for _ in range(150):
        y0 = int(rng.integers(0, padded.shape[0] - 160))
        x0 = int(rng.integers(0, padded.shape[1] - 160))
        win = padded[y0:y0 + 160, x0:x0 + 160].copy()
        near = ndimage.binary_dilation(win, iterations=2) & ~win
        win |= near & (rng.random(win.shape) < 0.05)
        assert np.array_equal(edt_kernels.squared_edt(win), kernels.squared_edt(win))


def test_squared_edt_on_long_rows_takes_the_int64_path() -> None:
    """Masks whose squared distances may exceed int32 ((h - 1)^2 + (w - 1)^2 > 2^31 - 1) are
    transformed in int64 and capped at ``SQ_FAR``, as before."""
    rng = np.random.default_rng(1)
    for shape in [(1, 50_000), (2, 47_000), (50_000, 1)]:
        mask = np.zeros(shape, dtype=np.bool_)
        flat = mask.reshape(-1)
        flat[rng.integers(0, flat.size, 3)] = True
        got = edt_kernels.squared_edt(mask)
        assert np.array_equal(got, kernels.squared_edt(mask))
        one = np.zeros(shape, dtype=np.bool_)
        one.reshape(-1)[0] = True
        assert np.array_equal(edt_kernels.squared_edt(one), kernels.squared_edt(one))
        assert int(edt_kernels.squared_edt(one).reshape(-1)[-1]) == min(
            (flat.size - 1) ** 2, int(SQ_FAR))


def test_inflate_window_known_equals_inflate_sq() -> None:
    rng = np.random.default_rng(3)
    lut = _cost_table(0.025, 0.21, 0.55, 10.0)
    n_exposed = n_hidden = 0
    for it in range(600):
        h, w = (int(x) for x in rng.integers(2, 60, 2))
        lethal = rng.random((h, w)) < rng.choice([0.0, 0.01, 0.05, 0.3])
        unknown = (rng.random((h, w)) < rng.choice([0.0, 0.01, 0.2, 0.9])) & ~lethal
        if it % 4 == 0 and w > 4:  # unknown space only behind a wall (not exposed)
            unknown[:] = False
            unknown[:, :3] = True
            lethal[:, 3] = True
            unknown &= ~lethal
        any_l, any_u = bool(lethal.any()), bool(unknown.any())
        if any_u:
            exposed = bool(kernels._any_exposed(unknown, lethal))
            n_exposed += exposed
            n_hidden += not exposed
        want = inflate_sq(lethal, 0.025, 0.21, 0.55, 10.0, unknown)
        got = edt_kernels.inflate_window_known(lethal, unknown, lut, 0.025, any_l, any_u)
        for a, b in zip(want, got, strict=True):
            assert a.dtype == b.dtype
            assert np.array_equal(a, b)
    assert n_exposed > 50 and n_hidden > 50


def test_warm_up_compiles_the_transform() -> None:
    edt_kernels.warm_up()
    assert edt_kernels.squared_edt.signatures and edt_kernels.inflate_window_known.signatures
