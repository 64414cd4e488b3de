"""Procedural textures for the city: uint8 RGB images, seamlessly tileable.

Every texture carries multi-scale noise down to the pixel so that a block matcher
(OpenCV StereoSGBM) finds unambiguous matches on it: there are no large uniform
areas. All noise is periodic (made in the Fourier domain), so the images tile with
``GL_REPEAT`` without seams. Image row 0 is the *top* of the texture: with the
OBJ/OpenGL UV convention (``v = 0`` at the bottom row) a facade mapped with
``v = z / tile_m`` has its ground at the bottom of the image.

All randomness comes from the ``numpy.random.Generator`` passed in; the same
generator state gives bit-identical images.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.errors import InvalidValueError

Image = NDArray[np.uint8]
FloatImage = NDArray[np.float64]

#: Metres covered by one repeat of the facade textures (4 window columns, 2 floors).
FACADE_TILE_M = 6.0
#: Horizontal window pitch and floor height on the facade textures, metres.
WINDOW_PITCH_M = 1.5
FLOOR_HEIGHT_M = 3.0
#: Metres covered by one repeat of the ground textures.
ASPHALT_TILE_M = 12.0
SIDEWALK_TILE_M = 4.0
CONCRETE_TILE_M = 4.0
FOLIAGE_TILE_M = 2.0
BARK_TILE_M = 1.0


def fractal_noise(
    rng: np.random.Generator, shape: tuple[int, int], beta: float = 1.6
) -> FloatImage:
    """Periodic noise with an amplitude spectrum falling as ``1 / f**beta``.

    Args:
        rng: source of randomness.
        shape: ``(H, W)`` pixels.
        beta: spectral slope; larger means smoother (more large-scale energy).

    Returns:
        ``(H, W) float64`` zero-mean, unit-std noise that tiles seamlessly.
    """
    h, w = shape
    white = rng.standard_normal((h, w))
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.fftfreq(w)[None, :]
    f = np.sqrt(fx * fx + fy * fy)
    f[0, 0] = 1.0
    spec = np.fft.fft2(white) / f**beta
    spec[0, 0] = 0.0
    out = np.real(np.fft.ifft2(spec))
    return (out - out.mean()) / (out.std() + 1e-12)


def _detail(rng: np.random.Generator, shape: tuple[int, int]) -> FloatImage:
    """Mix of fine grain and mid-scale noise, unit std: the matcher's friend."""
    grain = rng.standard_normal(shape)
    mid = fractal_noise(rng, shape, beta=1.0)
    return 0.6 * grain + 0.8 * mid


def _to_uint8(rgb: FloatImage) -> Image:
    return np.clip(np.rint(rgb), 0, 255).astype(np.uint8)


def _colourise(base_rgb: NDArray[np.float64], lum: FloatImage) -> FloatImage:
    """``(H, W, 3)`` image: a base colour modulated by a luminance offset field."""
    return np.asarray(base_rgb, dtype=np.float64)[None, None, :] + lum[:, :, None]


def _windows(
    rng: np.random.Generator, img: FloatImage, frame_rgb: NDArray[np.float64]
) -> FloatImage:
    """Paint the window grid (4 columns x 2 floors per tile) onto a facade image."""
    size = img.shape[0]
    px_per_m = size / FACADE_TILE_M
    win_w = int(round(0.9 * px_per_m))
    win_h = int(round(1.5 * px_per_m))
    sill = int(round(0.9 * px_per_m))
    frame = max(3, int(round(0.07 * px_per_m)))
    pitch = int(round(WINDOW_PITCH_M * px_per_m))
    floor = int(round(FLOOR_HEIGHT_M * px_per_m))
    out = img.copy()
    glass_noise = fractal_noise(rng, img.shape[:2], beta=1.4)
    grain = rng.standard_normal(img.shape[:2])
    for f in range(int(round(FACADE_TILE_M / FLOOR_HEIGHT_M))):
        bottom = size - f * floor - sill  # image row of the window bottom (exclusive)
        top = bottom - win_h
        for c in range(int(round(FACADE_TILE_M / WINDOW_PITCH_M))):
            left = c * pitch + (pitch - win_w) // 2
            right = left + win_w
            sl = np.s_[top - frame : bottom + frame, left - frame : right + frame]
            out[sl] = frame_rgb + 10.0 * grain[sl][:, :, None]
            # sill: a lighter ledge below the window
            ledge = np.s_[bottom + frame : bottom + 2 * frame, left - 2 * frame : right + 2 * frame]
            out[ledge] = frame_rgb * 1.1 + 12.0 * grain[ledge][:, :, None]
            g = np.s_[top:bottom, left:right]
            shade = rng.uniform(25.0, 70.0)
            tint = np.array([0.85, 0.95, 1.1]) * shade
            refl = 22.0 * glass_noise[g] + 9.0 * grain[g]
            pane = tint[None, None, :] + refl[:, :, None]
            # a lighter curtain/blind over the top part of some windows
            if rng.random() < 0.5:
                k = int(rng.uniform(0.15, 0.6) * win_h)
                pane[:k] += rng.uniform(40.0, 110.0)
            # mullion: a vertical frame bar splitting the pane
            mid = win_w // 2
            pane[:, mid - frame // 2 : mid + (frame + 1) // 2] = frame_rgb
            out[g] = pane
    return out


def brick_facade(
    rng: np.random.Generator, tint: tuple[float, float, float] | None = None, size: int = 512
) -> Image:
    """Brick facade with a grid of framed windows.

    One repeat spans :data:`FACADE_TILE_M` metres square: 4 window columns
    (:data:`WINDOW_PITCH_M` apart) and 2 floors (:data:`FLOOR_HEIGHT_M` high).

    Args:
        rng: source of randomness.
        tint: brick base colour, RGB 0-255 (``None``: a random red-brown).
        size: image side in pixels (a multiple of 64).

    Returns:
        ``(size, size, 3) uint8`` RGB image.
    """
    if tint is None:
        tint = (rng.uniform(120, 175), rng.uniform(55, 95), rng.uniform(40, 70))
    base = np.asarray(tint, dtype=np.float64)
    rows = size // 8
    course = size / rows
    per_row = 20
    blen = size / per_row
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float64)
    row = np.floor(yy / course).astype(int)
    xs = xx + (row % 2) * blen / 2.0
    col = np.floor(xs / blen).astype(int) % per_row
    brick_id = row * per_row + col
    brick_shade = rng.normal(0.0, 14.0, rows * per_row)[brick_id]
    mortar = ((yy % course) < 1.5) | ((xs % blen) < 1.5)
    lum = brick_shade + 9.0 * _detail(rng, (size, size)) + 10.0 * fractal_noise(rng, (size, size))
    img = _colourise(base, lum)
    grey = 12.0 * rng.standard_normal((int(mortar.sum()), 1))
    img[mortar] = np.array([175.0, 170.0, 160.0]) + grey
    frame_rgb = np.array([225.0, 222.0, 215.0]) if rng.random() < 0.5 else np.array([60, 55, 50.0])
    return _to_uint8(_windows(rng, img, frame_rgb))


def plaster_facade(
    rng: np.random.Generator, tint: tuple[float, float, float] | None = None, size: int = 512
) -> Image:
    """Plaster (render) facade with stains, floor bands and framed windows.

    Same layout as :func:`brick_facade`.

    Args:
        rng: source of randomness.
        tint: plaster colour, RGB 0-255 (``None``: a random pale colour).
        size: image side in pixels (a multiple of 64).

    Returns:
        ``(size, size, 3) uint8`` RGB image.
    """
    if tint is None:
        tint = (rng.uniform(170, 225), rng.uniform(160, 215), rng.uniform(130, 195))
    base = np.asarray(tint, dtype=np.float64)
    lum = (
        14.0 * fractal_noise(rng, (size, size), beta=1.8)
        + 8.0 * _detail(rng, (size, size))
        + 6.0 * rng.standard_normal((size, size))
    )
    img = _colourise(base, lum)
    # a horizontal band (cornice line) at each floor level
    floor = int(round(FLOOR_HEIGHT_M * size / FACADE_TILE_M))
    band = max(4, size // 64)
    for f in range(size // floor):
        r = size - f * floor
        img[max(0, r - band) : r] *= 0.82
    frame_rgb = base * 0.55 if rng.random() < 0.5 else np.array([235.0, 235.0, 230.0])
    return _to_uint8(_windows(rng, img, frame_rgb))


def asphalt(rng: np.random.Generator, size: int = 1024) -> Image:
    """Noisy grey asphalt with aggregate grain, blotches, patches and cracks.

    One repeat spans :data:`ASPHALT_TILE_M` metres. Lane markings are geometry
    (see :mod:`stereoloc_gym.world.city`), not part of this texture.

    Args:
        rng: source of randomness.
        size: image side in pixels.

    Returns:
        ``(size, size, 3) uint8`` RGB image.
    """
    shape = (size, size)
    lum = (
        18.0 * rng.standard_normal(shape)
        + 10.0 * fractal_noise(rng, shape, beta=1.0)
        + 12.0 * fractal_noise(rng, shape, beta=2.2)
    )
    # darker repair patches (periodic rectangles)
    for _ in range(6):
        y0, x0 = rng.integers(0, size, 2)
        h, w = rng.integers(size // 20, size // 5, 2)
        ys = (np.arange(y0, y0 + h) % size)[:, None]
        xs = (np.arange(x0, x0 + w) % size)[None, :]
        lum[ys, xs] -= rng.uniform(8, 18)
    # thin tar-filled cracks: random walks
    for _ in range(10):
        y, x = rng.uniform(0, size, 2)
        ang = rng.uniform(0, 2 * np.pi)
        for _ in range(int(rng.integers(80, 300))):
            ang += rng.normal(0, 0.25)
            y, x = y + np.sin(ang), x + np.cos(ang)
            lum[int(y) % size, int(x) % size] -= 35.0
    img = _colourise(np.array([92.0, 92.0, 95.0]), lum)
    return _to_uint8(img)


def sidewalk(rng: np.random.Generator, size: int = 512) -> Image:
    """Paving slabs (0.5 m squares) with grout lines, per-slab tint and grain.

    One repeat spans :data:`SIDEWALK_TILE_M` metres.

    Args:
        rng: source of randomness.
        size: image side in pixels (a multiple of 8).

    Returns:
        ``(size, size, 3) uint8`` RGB image.
    """
    n = int(round(SIDEWALK_TILE_M / 0.5))
    slab = size / n
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float64)
    sid = (np.floor(yy / slab) * n + np.floor(xx / slab)).astype(int)
    shade = rng.normal(0.0, 12.0, n * n)[sid]
    lum = shade + 12.0 * _detail(rng, (size, size)) + 8.0 * fractal_noise(rng, (size, size))
    grout = ((yy % slab) < 2.0) | ((xx % slab) < 2.0)
    lum[grout] -= 55.0
    return _to_uint8(_colourise(np.array([165.0, 160.0, 152.0]), lum))


def concrete(rng: np.random.Generator, size: int = 512, lights: bool = True) -> Image:
    """Stained concrete panels; optionally with a strip of lamps (tunnel walls).

    One repeat spans :data:`CONCRETE_TILE_M` metres.

    Args:
        rng: source of randomness.
        size: image side in pixels.
        lights: paint a row of bright lamps near the top of the tile.

    Returns:
        ``(size, size, 3) uint8`` RGB image.
    """
    shape = (size, size)
    lum = (
        16.0 * fractal_noise(rng, shape, beta=1.9)
        + 9.0 * _detail(rng, shape)
        + 5.0 * rng.standard_normal(shape)
    )
    img = _colourise(np.array([140.0, 138.0, 132.0]), lum)
    joint = max(2, size // 200)
    img[:, :joint] -= 45.0
    img[size // 2 : size // 2 + joint, :] -= 35.0
    if lights:
        h = max(4, size // 40)
        w = size // 5
        r0 = size // 8
        for x0 in (size // 10, size // 10 + size // 2):
            img[r0 : r0 + h, x0 : x0 + w] = 245.0 + 8.0 * rng.standard_normal((h, w, 1))
    return _to_uint8(img)


def foliage(rng: np.random.Generator, size: int = 256) -> Image:
    """Leafy green texture with dark gaps; one repeat spans :data:`FOLIAGE_TILE_M` m.

    Args:
        rng: source of randomness.
        size: image side in pixels.

    Returns:
        ``(size, size, 3) uint8`` RGB image.
    """
    shape = (size, size)
    leaves = fractal_noise(rng, shape, beta=0.9)
    lum = 28.0 * leaves + 10.0 * rng.standard_normal(shape)
    lum[leaves < -0.8] -= 35.0
    hue = fractal_noise(rng, shape, beta=2.0)
    base = np.stack([60.0 + 12.0 * hue, 105.0 + 6 * hue, 45.0 - 5 * hue], axis=-1)
    return _to_uint8(base + lum[:, :, None] * np.array([0.6, 1.0, 0.5]))


def bark(rng: np.random.Generator, size: int = 256) -> Image:
    """Brown bark with vertical furrows; one repeat spans :data:`BARK_TILE_M` m.

    Args:
        rng: source of randomness.
        size: image side in pixels.

    Returns:
        ``(size, size, 3) uint8`` RGB image.
    """
    shape = (size, size)
    n = fractal_noise(rng, shape, beta=1.2)
    # stretch vertically: average over rows with a periodic box filter
    k = 12
    streak = sum(np.roll(n, s, axis=0) for s in range(-k, k + 1)) / (2 * k + 1)
    lum = 35.0 * streak + 12.0 * rng.standard_normal(shape)
    return _to_uint8(_colourise(np.array([92.0, 70.0, 52.0]), lum))


#: Atlas layout of :func:`car_paint_atlas`: a 4x4 grid of cells.
ATLAS_CELLS = 4
#: Cells (row, col) holding glass and tyre rubber; both are symmetric under a
#: vertical flip of the image so that either UV convention gives the same result.
GLASS_CELLS = ((1, 3), (2, 3))
TYRE_CELLS = ((0, 3), (3, 3))
PAINT_CELLS = tuple((r, c) for r in range(4) for c in range(3))


def car_paint_atlas(rng: np.random.Generator, size: int = 512) -> Image:
    """An atlas of car paints, glass and tyre rubber for UV-mapped car boxes.

    Cells (see :data:`PAINT_CELLS`, :data:`GLASS_CELLS`, :data:`TYRE_CELLS`) are
    ``size / 4`` pixels square; each paint cell has its own colour with metallic
    flake grain and soft reflections.

    Args:
        rng: source of randomness.
        size: image side in pixels (a multiple of 4).

    Returns:
        ``(size, size, 3) uint8`` RGB image.
    """
    c = size // ATLAS_CELLS
    out = np.zeros((size, size, 3))
    palette = np.array(
        [
            [200, 30, 30],
            [30, 60, 170],
            [230, 230, 230],
            [30, 30, 35],
            [150, 150, 155],
            [20, 110, 60],
            [235, 190, 40],
            [120, 20, 30],
            [90, 140, 200],
            [200, 110, 30],
            [70, 70, 80],
            [180, 170, 140],
        ],
        dtype=np.float64,
    )
    for i, (r, col) in enumerate(PAINT_CELLS):
        lum = 14.0 * fractal_noise(rng, (c, c), beta=1.8) + 9.0 * rng.standard_normal((c, c))
        out[r * c : (r + 1) * c, col * c : (col + 1) * c] = palette[i] + lum[:, :, None]
    for r, col in GLASS_CELLS:
        lum = 25.0 * fractal_noise(rng, (c, c), beta=1.5) + 8.0 * rng.standard_normal((c, c))
        out[r * c : (r + 1) * c, col * c : (col + 1) * c] = (
            np.array([45, 55, 65.0]) + lum[:, :, None]
        )
    for r, col in TYRE_CELLS:
        lum = 8.0 * rng.standard_normal((c, c))
        out[r * c : (r + 1) * c, col * c : (col + 1) * c] = 28.0 + lum[:, :, None]
    return _to_uint8(out)


def with_contrast(img: Image, contrast: float) -> Image:
    """The texture with its variation about the per-channel mean scaled by ``contrast``.

    Args:
        img: ``(H, W, 3)`` uint8 texture.
        contrast: ``(0, 1]``; 1 returns ``img`` itself (bit for bit).

    Returns:
        ``(H, W, 3)`` uint8: ``mean + contrast * (img - mean)``, rounded.
    """
    if contrast == 1.0:
        return img
    if not 0.0 < contrast < 1.0:
        raise InvalidValueError(f"texture contrast must be in (0, 1], got {contrast!r}")
    f = img.astype(np.float64)
    mean = f.mean(axis=(0, 1), keepdims=True)
    return _to_uint8(mean + contrast * (f - mean))


def local_std(img: Image, window: int = 7) -> FloatImage:
    """Local standard deviation of the grey level over ``window`` pixel squares.

    Args:
        img: ``(H, W, 3)`` or ``(H, W)`` uint8 image.
        window: side of the square window, pixels.

    Returns:
        ``(H, W) float64`` standard deviation in grey levels.
    """
    import cv2

    g = img.astype(np.float64)
    if g.ndim == 3:
        g = g.mean(axis=2)
    m = cv2.blur(g, (window, window))
    m2 = cv2.blur(g * g, (window, window))
    return np.sqrt(np.maximum(m2 - m * m, 0.0))
