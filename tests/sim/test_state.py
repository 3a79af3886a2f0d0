"""The per-drop state and the droplet frame are declared as columns once (model.md sections 3, 7);
the simulation records the most drops alive in a frame for the render's pool."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.config import parse_shot
from pipeline.io.simframes import FRAME_COLUMNS, OPTIONAL_FRAME_COLUMNS, read_droplets, shot_paths, write_droplets
from pipeline.sim.models.physical import PhysicalState
from pipeline.sim.stage import simulate_shot
from pipeline.sim.state import DropletState, initial_arrays


def _state(cls=DropletState, n=4):
    shot = parse_shot({"droplets": {"count": n}})
    arrays = initial_arrays(shot, np.random.default_rng(0))
    if cls is PhysicalState:
        arrays |= dict(parent=np.full(n, -1), elongation=np.ones(n), hx=np.zeros(n), hy=-np.ones(n),
                       pearl_run=np.zeros(n))
    return cls(**arrays)


def test_a_state_is_built_from_exactly_its_columns_with_their_dtypes():
    arrays = _state().arrays()
    DropletState(**arrays)
    with pytest.raises(ValueError, match="columns"):
        DropletState(**{k: v for k, v in arrays.items() if k != "stamp_y"})
    with pytest.raises(ValueError, match="column alive"):
        DropletState(**arrays | {"alive": arrays["alive"].astype(np.int8)})
    with pytest.raises(ValueError, match="column x"):
        DropletState(**arrays | {"x": arrays["x"][:2]})


def test_a_models_extra_columns_travel_with_select_and_append():
    s = _state(PhysicalState)
    s.parent[:] = [5, 6, 7, 8]
    kept = s.select(np.array([True, False, True, False]))
    assert kept.parent.tolist() == [5, 7] and type(kept) is PhysicalState
    both = kept.append(s.select(np.array([False, False, False, True])))
    assert both.parent.tolist() == [5, 7, 8] and both.id.tolist() == [s.id[0], s.id[2], s.id[3]]
    assert {c.name for c in PhysicalState.COLUMNS} >= {"parent", "elongation", "hx", "hy", "pearl_run"}


def test_the_droplet_frame_checks_its_columns(tmp_path):
    n = 3
    table = {c.name: np.zeros((n, *c.shape), c.dtype) for c in FRAME_COLUMNS}
    write_droplets(tmp_path / "a.npz", **table)
    assert list(read_droplets(tmp_path / "a.npz")) == [c.name for c in FRAME_COLUMNS]
    extra = {c.name: np.zeros((n, *c.shape), c.dtype) for c in OPTIONAL_FRAME_COLUMNS}
    write_droplets(tmp_path / "b.npz", **table, **dict(reversed(extra.items())))  # written in schema order
    assert list(read_droplets(tmp_path / "b.npz")) == [c.name for c in (*FRAME_COLUMNS, *OPTIONAL_FRAME_COLUMNS)]
    with pytest.raises(ValueError, match="column uv"):
        write_droplets(tmp_path / "c.npz", **table | {"uv": np.zeros((n, 3))})
    with pytest.raises(ValueError, match="no column 'colour'"):
        write_droplets(tmp_path / "c.npz", **table, colour=np.zeros(n))
    assert not (tmp_path / "c.npz").exists()


@pytest.mark.parametrize("model", ["jonsson-hast", "physical"])
def test_the_manifest_records_the_most_drops_alive_in_any_frame(tmp_path, model):
    extra = {"rain": {"rate": 400.0}} if model == "physical" else {}
    shot = parse_shot({
        "shot": {"frames": 12, "fps": 24}, "surface": {"texture": "flat", "size": [0.1, 0.1], "resolution": 32},
        "droplets": {"count": 6, "region": [[0.1, 0.9], [0.05, 0.2]]}, "trail": {"resolution": 32},
        "physics": {"model": model}, **extra,
    })
    paths = shot_paths("s", tmp_path)
    manifest = simulate_shot(shot, paths)
    alive = [int(read_droplets(paths.droplets(f))["alive"].sum()) for f in range(1, 13)]
    assert manifest["max_live"] == max(alive)
    assert len(set(alive)) > 1  # drops came and went, so the maximum is not just the first frame
