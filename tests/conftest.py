"""Shared fixtures. Render-stage fixtures are prefixed `render_` (issue 3)."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def render_variant() -> str:
    """The Mitsuba variant `--variant auto` picks here (llvm_ad_rgb when libLLVM works), set."""
    import mitsuba as mi

    from pipeline.variants import choose_variant

    variant = choose_variant("auto")
    mi.set_variant(variant)
    return variant
