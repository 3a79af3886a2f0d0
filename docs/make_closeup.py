"""Renders docs/closeup.png: a sliding (elongated) and a resting drop as caps on the procedural
brick wall, 128 spp, denoised. Run from the checkout: .venv/bin/python docs/make_closeup.py
"""

from pathlib import Path

import mitsuba as mi
import numpy as np

from pipeline.render.variants import choose_variant

mi.set_variant(choose_variant("auto"))

from pipeline.config import parse_shot  # noqa: E402  (after the variant is set)
from pipeline.geometry import surface_frame  # noqa: E402
from pipeline.io.images import to_srgb8, write_png  # noqa: E402
from pipeline.render.denoise import denoise  # noqa: E402
from pipeline.render.frame import frame_data  # noqa: E402
from pipeline.render.scene import scene_dict  # noqa: E402
from pipeline.sim.surface import build_surface  # noqa: E402
from pipeline.testing.refcases import place_droplets  # noqa: E402

shot = parse_shot(
    {
        "surface": {"texture": "brick_wall", "size": [0.08, 0.045], "tilt": 90, "bump_height": 0.004,
                    "resolution": 1024},
        "droplets": {"count": 0, "contact_angle": 70},
        "trail": {"resolution": 256, "wet_darkening": 0.45, "wet_coat": 0.08, "wet_roughness": 0.5,
                  "dry_roughness": 0.7},
        # One mi.render at 128 spp: the independent sampler takes any count (multijitter rounds it).
        "render": {"resolution": [960, 540], "droplet_geometry": "caps", "sampler": "independent"},
        "camera": {"framing": "fill"},
        "shot": {"seed": 7},
    },
    "closeup",
)
maps = build_surface(shot.surface, seed=7).maps()
drops = place_droplets(shot, [(0.35, 0.55), (0.68, 0.45)], [0.006, 0.004])
down = -np.asarray(surface_frame(90)[1])
drops.update(elongation=np.array([1.8, 1.0]), heading=np.stack([down, down]), parent=np.array([-1, -1]))
wet = np.zeros((144, 256), np.float32)
wet[:80, 80:100] = 1.0  # the sliding drop's track above it
scene = mi.load_dict(scene_dict(shot, maps, frame_data(shot, maps, drops, wet), pool_size=2, aovs=True))
image = np.array(mi.render(scene, spp=128, seed=1))
beauty, normal, albedo = (image[..., i:j].astype(np.float32) for i, j in ((0, 3), (5, 8), (8, 11)))
rgb = denoise(beauty, albedo, normal)
write_png(Path(__file__).with_name("closeup.png"), to_srgb8(rgb))
