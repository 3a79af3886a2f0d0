"""Image comparisons at low spp against stored references (testing.md; Mitsuba's method).

`pytest -m image` runs exactly this suite. References are made by `droplets refs --update`
(or `pytest --update-refs`), never by a test; a missing reference fails. Each deliberate
change in refcases.MUTATIONS must be rejected by the same comparison that accepts the
unchanged scene, and the unchanged scene must also pass at another seed.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
import pytest

from pipeline.testing.imagecompare import Comparison, Thresholds, compare, write_failure_artifacts
from pipeline.testing.refcases import (
    CASES,
    MUTATIONS,
    OTHER_SEED,
    TEST_SEED,
    CaseScene,
    read_reference,
    render_case,
)

pytestmark = pytest.mark.image

ERROR_DIR = Path(__file__).resolve().parents[1] / "error_output"


@cache
def scene(name: str) -> CaseScene:
    return CASES[name].build()


def check(
    name: str, case_scene: CaseScene, variant: str, seed: int, thresholds: Thresholds, label: str,
    folder: Path | None = None,
):
    try:
        ref, var, _ = read_reference(name, folder)
    except FileNotFoundError as exc:
        pytest.fail(f"{label}: {exc}")
    height, width = ref.shape[:2]
    spp = thresholds.test_spp(width, height)
    rgb, _ = render_case(case_scene, spp, seed, variant)
    result = compare(rgb, ref, var, spp, thresholds)
    print(f"{label} ({variant}, {spp} spp, seed {seed}): {result.summary()}")
    return result, rgb, ref


def fail_with_artifacts(label: str, rgb: np.ndarray, ref: np.ndarray, result: Comparison, why: str) -> None:
    folder = write_failure_artifacts(ERROR_DIR, label, rgb, ref, result)
    pytest.fail(f"{label}: {why}: {result.summary()}; test, reference, difference and p-values in {folder}")


@cache
def unchanged(name: str):
    """The unchanged case at the test seed, rendered and compared once per session."""
    case = CASES[name]
    return check(name, scene(name), case.variant, TEST_SEED, case.thresholds, name)


@pytest.mark.parametrize("name", list(CASES))
def test_render_matches_reference(name, references):
    result, rgb, ref = unchanged(name)
    if not result.passed:
        fail_with_artifacts(name, rgb, ref, result, "differs from its reference")


@pytest.mark.parametrize("name", ["droplet_flat", "trail", "shipped_frame"])
def test_unchanged_scene_passes_at_another_seed(name, references):
    """A comparison that rejects fresh noise is too tight."""
    case = CASES[name]
    result, rgb, ref = check(name, scene(name), case.variant, OTHER_SEED, case.thresholds, f"{name}_seed{OTHER_SEED}")
    if not result.passed:
        fail_with_artifacts(f"{name}_seed{OTHER_SEED}", rgb, ref, result, "rejected at another seed")


@pytest.mark.parametrize("mutation", list(MUTATIONS))
def test_deliberate_change_is_rejected(mutation, references):
    """A comparison that accepts a wrong picture is too loose. (Rejection only means something
    where the same comparison accepts the unchanged scene: a stale reference rejects everything.)"""
    name, mutate = MUTATIONS[mutation]
    case = CASES[name]
    assert unchanged(name)[0].passed, f"{name} itself does not match its reference; see test_render_matches_reference"
    result, _, _ = check(name, mutate(scene(name)), case.variant, TEST_SEED, case.thresholds, f"{name}+{mutation}")
    assert not result.passed, f"{mutation} was accepted as {name}: {result.summary()}"


def test_missing_reference_fails(tmp_path):
    with pytest.raises(pytest.fail.Exception, match="droplets refs --update droplet_flat"):
        check("droplet_flat", scene("droplet_flat"), "llvm_ad_rgb", TEST_SEED, CASES["droplet_flat"].thresholds,
              "droplet_flat", folder=tmp_path)
