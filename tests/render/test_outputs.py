"""The output seam (pipeline/render/outputs): outputs registered by name, named channels in one
table, a loop that writes whatever is registered and refuses an output that writes what it did
not declare. Tiny renders (32x18, 2 spp)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import OpenEXR
import pytest

from pipeline.cli import main
from pipeline.config import load_shot
from pipeline.render import outputs
from pipeline.render.channels import AOVS, BEAUTY, aov_list, aov_slices, tensor_channels
from pipeline.render.outputs import Channel, FrameContext, Output

TINY = """
[shot]
name = "tiny"
frames = 3
seed = 2
[surface]
texture = "brick"
size = [0.2, 0.2]
[droplets]
count = 4
radius = [0.004, 0.008]
[trail]
resolution = 64
"""
SMALL = ["--resolution", "32x18", "--spp", "2"]


class Stripes(Output):
    """A test output: the frame number in one float channel, and a header attribute."""

    name = "stripes"

    def __init__(self, extra: bool = False):
        self.extra = extra

    def enabled(self, shot) -> bool:
        return True

    def channels(self, shot):
        return (Channel("stripes.Y", np.float32),)

    def compute(self, ctx: FrameContext):
        assert ctx.renderer.scene is not None and ctx.frame_data is ctx.renderer.current
        h, w = ctx.image.shape[:2]
        assert ctx.neighbour(1).radii is not None  # the neighbours read from the simulation
        out = {"stripes.Y": np.full((h, w), ctx.frame, np.float32)}
        if self.extra:
            out["undeclared.Y"] = np.zeros((h, w), np.float32)
        return out

    def header(self, ctx):
        return {"stripes": f"frame {ctx.frame}"}


def shot_file(tmp_path: Path, extra: str = "") -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY + extra)
    return path


def test_the_aov_table_is_what_the_integrator_asks_for_and_where_it_lies():
    assert aov_list() == "z:depth,n:sh_normal,alb:albedo"
    where = aov_slices()
    assert where["depth"] == slice(4, 5) and where["normal"] == slice(5, 8) and where["albedo"] == slice(8, 11)
    assert tensor_channels(True) == len(BEAUTY) + sum(a.width for a in AOVS) == 11
    assert aov_slices(("normal", "albedo"), start=0) == {"normal": slice(0, 3), "albedo": slice(3, 6)}


def test_an_output_registered_by_name_reaches_the_exr_without_touching_the_loop(
    tmp_path, monkeypatch, render_variant
):
    monkeypatch.setitem(outputs.OUTPUTS, "stripes", Stripes())
    assert main(["render", str(shot_file(tmp_path)), "--out", str(tmp_path / "o"), "--frames", "2", *SMALL]) == 0
    with OpenEXR.File(str(tmp_path / "o" / "frames" / "tiny.0002.exr"), separate_channels=True) as exr:
        channels = {n: np.array(c.pixels) for n, c in exr.channels().items()}
        header = dict(exr.header())
    assert set(channels) == {"R", "G", "B", "A", "stripes.Y"}
    assert (channels["stripes.Y"] == 2).all() and header["stripes"] == "frame 2"


def test_an_output_writing_an_undeclared_channel_is_refused(tmp_path, monkeypatch, render_variant):
    monkeypatch.setitem(outputs.OUTPUTS, "stripes", Stripes(extra=True))
    with pytest.raises(ValueError, match="undeclared.Y"):
        main(["render", str(shot_file(tmp_path)), "--out", str(tmp_path / "o"), "--frames", "1", *SMALL])
    assert not list((tmp_path / "o" / "frames").glob("*.exr"))


def test_the_memory_estimate_sums_the_outputs_channels(tmp_path, monkeypatch):
    from pipeline.resources import RENDER_BYTES_PER_PIXEL_CHANNEL, render_estimate

    shot = load_shot(shot_file(tmp_path))
    before = render_estimate(shot).memory
    monkeypatch.setitem(outputs.OUTPUTS, "stripes", Stripes())
    after = render_estimate(shot).memory
    width, height = shot.render.resolution
    assert after - before == width * height * RENDER_BYTES_PER_PIXEL_CHANNEL  # one channel more


def test_the_enabled_outputs_and_their_channels_follow_the_render_keys(tmp_path):
    plain = load_shot(shot_file(tmp_path))
    assert [o.name for o in outputs.enabled_outputs(plain)] == ["beauty"]
    assert [c.name for c in outputs.frame_channels(plain)] == ["R", "G", "B", "A"]
    full = plain.with_overrides("render", aovs=True, denoise=True)
    names = [c.name for c in outputs.frame_channels(full)]
    assert names == [
        "R", "G", "B", "A", "noisy.R", "noisy.G", "noisy.B", "Z", "N.X", "N.Y", "N.Z",
        "albedo.R", "albedo.G", "albedo.B", "droplet.Y",
    ]


def test_finishers_run_after_those_they_read():
    assert [f.name for f in outputs.finishers(["contact_sheet"])] == ["previews", "contact_sheet"]
    with pytest.raises(KeyError, match="movie"):
        outputs.finishers(["movie"])


def test_a_clean_render_prints_nothing_on_stderr_but_its_bar(tmp_path, capfd, render_variant):
    """No OpenEXR 'Unable to open file' for frames not on disk yet, nor for a damaged one."""
    shot = shot_file(tmp_path)
    out = tmp_path / "o"
    assert main(["simulate", str(shot), "--out", str(out)]) == 0
    capfd.readouterr()
    assert main(["render", str(shot), "--out", str(out), "--frames", "1-2", *SMALL]) == 0
    err = capfd.readouterr().err
    assert "EXR_ERR" not in err and "Unable to open" not in err, err
    damaged = out / "frames" / "tiny.0002.exr"
    damaged.write_bytes(damaged.read_bytes()[:300])
    assert main(["render", str(shot), "--out", str(out), "--frames", "1-3", *SMALL]) == 0
    err = capfd.readouterr().err
    assert "EXR_ERR" not in err and "Unable to open" not in err, err
    assert OpenEXR.File(str(damaged), header_only=True).header()["frame"] == 2  # rendered again
