# Run: python scenes/backplates/make_street.py (rewrites street.png beside it)
"""Procedural backplate: a wet evening street seen through a window (sky, facades with lit
windows, a hedge, parked cars with lights, the street), softly blurred. Seeded, deterministic."""
from pathlib import Path

import numpy as np
from PIL import Image
from scipy.ndimage import gaussian_filter

rng = np.random.default_rng(9)
H, W = 270, 480
y = np.linspace(0, 1, H)[:, None] * np.ones((1, W))  # 0 top, 1 bottom
x = np.ones((H, 1)) * np.linspace(0, 1, W)[None, :]
img = np.zeros((H, W, 3))
# overcast dusk sky
sky = np.stack([0.50 + 0.10 * y, 0.58 + 0.08 * y, 0.70 + 0.02 * y], -1)
img[:] = sky
# facades: blocks of varying height and colour
col = 0
while col < W:
    w = rng.integers(50, 110)
    top = rng.uniform(0.08, 0.3)
    palette = [[1.0, 0.85, 0.7], [0.9, 0.9, 0.95], [1.0, 0.75, 0.6], [0.8, 0.8, 0.75]]
    tone = rng.uniform(0.25, 0.55) * np.array(rng.choice(palette))
    rows = slice(int(top * H), int(0.68 * H))
    img[rows, col : col + w] = tone
    # lit windows, warm, on a grid
    for wy in np.arange(top + 0.05, 0.6, 0.09):
        for wx in range(col + 8, col + w - 10, 18):
            if rng.random() < 0.45:
                warm = np.array([1.0, 0.78, 0.45]) * rng.uniform(0.8, 1.0)
                img[int(wy * H) : int(wy * H) + 10, wx : wx + 8] = warm
            else:
                img[int(wy * H) : int(wy * H) + 10, wx : wx + 8] = tone * 0.45
    col += w
# a hedge / trees in front of the facades
trees = gaussian_filter(rng.random((H, W)), 6)
trees = (trees - trees.mean()) / trees.std()
hedge_top = 0.55 + 0.05 * np.sin(x[0] * 13) + 0.03 * gaussian_filter(rng.standard_normal(W), 8) * 8
mask = (y > hedge_top[None, :]) & (y < 0.72)
green = np.stack([0.12 + 0.04 * trees, 0.26 + 0.07 * trees, 0.10 + 0.03 * trees], -1)
img[mask] = green[mask]
# the street: dark wet asphalt with reflections of the lights above it
street = y >= 0.72
asphalt = np.stack([0.10 + 0.05 * (y - 0.72), 0.11 + 0.05 * (y - 0.72), 0.13 + 0.05 * (y - 0.72)], -1)
img[street] = asphalt[street]
# cars: dark bodies with red tail lights and a couple of headlights
for cx in (60, 190, 330, 430):
    cw = rng.integers(70, 95)
    body = np.array(rng.choice([[0.35, 0.05, 0.05], [0.1, 0.12, 0.2], [0.5, 0.5, 0.52], [0.08, 0.08, 0.08]]))
    img[int(0.70 * H) : int(0.80 * H), cx : cx + cw] = body
    img[int(0.66 * H) : int(0.71 * H), cx + 12 : cx + cw - 14] = body * 0.7
    img[int(0.73 * H) : int(0.76 * H), cx : cx + 8] = (1.0, 0.12, 0.05)
    img[int(0.73 * H) : int(0.76 * H), cx + cw - 8 : cx + cw] = (1.0, 0.12, 0.05)
# street lamps: bright warm spots on posts
for lx in (140, 300, 455):
    img[int(0.30 * H) : int(0.72 * H), lx : lx + 3] = 0.08
    yy, xx = np.mgrid[0:H, 0:W]
    spot = np.exp(-(((yy - 0.30 * H) ** 2 + (xx - lx) ** 2) / 30.0))
    img += spot[..., None] * np.array([1.0, 0.85, 0.55])
# streaky reflections of the lights on the wet street
refl = gaussian_filter(np.clip(img[int(0.2 * H) : int(0.72 * H)][::-1], 0, 1) ** 3, (4, 1.5, 0))
n = min(refl.shape[0], H - int(0.72 * H))
img[int(0.72 * H) : int(0.72 * H) + n] += 0.35 * refl[:n]
img = gaussian_filter(img, (1.2, 1.2, 0))
img = np.clip(img, 0, 1)
Image.fromarray(np.round(img ** (1 / 1.0) * 255).astype(np.uint8)).save(
    Path(__file__).with_name("street.png"), optimize=True)
