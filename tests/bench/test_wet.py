"""`droplets bench wet`'s arithmetic (pipeline/bench/wet.py) on made-up renders, where the answer is known."""

from __future__ import annotations

import numpy as np

from pipeline.bench.wet import dry_shot, saturation, wet_figures
from pipeline.config import Shot


def renders(wet_scale: np.ndarray, wet_rows: slice = slice(0, 4)) -> tuple[dict, dict]:
    """A 8x8 dry frame of one brick colour; the wet one scales the colour (per channel) on
    `wet_rows`, where its albedo is darkened too. One drop pixel in the wet rows."""
    colour = np.array([0.5, 0.25, 0.2])
    dry_rgb = np.tile(colour, (8, 8, 1))
    wet_rgb = dry_rgb.copy()
    wet_rgb[wet_rows] *= wet_scale
    albedo = dry_rgb.copy()
    wet_albedo = wet_rgb.copy()
    drop = np.zeros((8, 8))
    drop[0, 0] = 1.0
    return (
        {"rgb": wet_rgb, "albedo": wet_albedo, "drop": drop},
        {"rgb": dry_rgb, "albedo": albedo, "drop": np.zeros((8, 8))},
    )


def test_darker_and_more_saturated_wet_ground_reads_so():
    wet, dry = renders(np.array([0.7, 0.5, 0.4]))  # dark channels darken most: more saturated
    figures = wet_figures(wet, dry)
    assert figures["wet_pixels"] == 4 * 8 - 1  # the wet rows less the drop
    assert 0.5 < figures["luminance_ratio"] < 0.7
    assert figures["saturation_wet"] > figures["saturation_dry"]
    assert figures["lighter"] == 0.0


def test_a_grey_veil_reads_as_less_saturated_and_lighter():
    # The failure: wet pixels pulled towards grey and lighter (the albedo still marks them wet).
    wet, dry = renders(np.array([0.9, 1.1, 1.2]))
    wet["albedo"][0:4] = dry["albedo"][0:4] * 0.8
    figures = wet_figures(wet, dry)
    assert figures["wet_pixels"] == 4 * 8 - 1
    assert figures["saturation_wet"] < figures["saturation_dry"]
    assert figures["luminance_ratio"] > 1.0 and figures["lighter"] == 1.0


def test_no_wet_pixels_is_said():
    wet, dry = renders(np.ones(3))
    assert wet_figures(wet, dry) == {"wet_pixels": 0}


def test_saturation_of_grey_is_zero_and_of_a_primary_one():
    assert saturation(np.array([0.3, 0.3, 0.3])) == 0.0
    assert saturation(np.array([0.4, 0.0, 0.0])) == 1.0


def test_the_dry_shot_turns_every_wet_effect_off():
    shot = Shot.model_validate({"trail": {"wet_model": "porous", "wet_coat": 0.1, "wet_roughness": 0.2}})
    dry = dry_shot(shot).trail
    assert (dry.wet_model, dry.wet_coat, dry.wet_darkening, dry.wet_roughness) == ("film", 0.0, 0.0, dry.dry_roughness)
