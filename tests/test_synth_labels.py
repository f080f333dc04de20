"""Labels of the synthetic world: valid Cityscapes ids, every class of the world seen in a drive, look-alikes."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from depthseg.io.images import read_png_unchanged, read_rgb
from depthseg.io.labels import (
    ID_TO_TRAIN_ID,
    IGNORE_INDEX,
    VALID_LABEL_IDS,
    colorize_label_ids,
    read_instance,
    read_semantic,
)
from depthseg.synth.scene import (
    BUILDING,
    BUS,
    BUS_PAINTS,
    FACADES,
    GLASS,
    INSTANCE_CLASSES,
    ROAD,
    SIDEWALK,
    SKY,
    TERRAIN,
    TRUCK,
    VEGETATION,
)
from depthseg.synth.world import SynthOptions, World
from tests.synth_fixtures import tiny_world  # noqa: F401


def test_semantics_files_hold_valid_cityscapes_ids(tiny_world):  # noqa: F811
    root = tiny_world / "data_semantics" / "training"
    ids = sorted(p.name for p in (root / "semantic").glob("*.png"))
    assert ids and ids == sorted(p.name for p in (root / "image_2").glob("*.png"))
    for name in ids:
        label = read_semantic(root / "semantic" / name)  # refuses ids outside the table
        assert set(np.unique(label).tolist()) <= VALID_LABEL_IDS
        np.testing.assert_array_equal(read_rgb(root / "semantic_rgb" / name), colorize_label_ids(label))
        inst_label, inst = read_instance(root / "instance" / name)
        np.testing.assert_array_equal(inst_label, label)
        assert read_png_unchanged(root / "instance" / name).dtype == np.uint16
        # instance numbers only on things (person, car, truck, bus)
        assert not inst[~np.isin(label, INSTANCE_CLASSES)].any()
        assert read_rgb(root / "image_2" / name).shape[:2] == label.shape


def test_every_class_of_the_world_appears_in_a_20_frame_drive():
    world = World(SynthOptions(out=Path("unused"), size=(310, 94), frames_per_drive=20, seed=11))
    scene = world.scene(1)
    seen: set[int] = set()
    instances: set[tuple[int, int]] = set()
    for k in range(20):
        frame = world.cameras[2].render(scene, k * 0.1)
        seen |= set(np.unique(frame.label).tolist())
        instances |= {(int(v) // 256, int(v) % 256) for v in np.unique(frame.instance) if v % 256}
    in_world = set(scene.prims.label.tolist()) | {ROAD, TERRAIN, SKY}
    assert in_world <= seen, sorted(in_world - seen)
    train_classes = {int(ID_TO_TRAIN_ID[i]) for i in seen} - {IGNORE_INDEX}
    assert len(train_classes) >= 12, sorted(seen)
    assert {c for c, _ in instances} >= {26, 27}  # cars and trucks carry instance numbers


def _mean_colour(rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
    return rgb[mask].astype(np.float64).mean(axis=0)


def test_look_alike_classes_differ_in_geometry_not_colour():
    world = World(SynthOptions(out=Path("unused"), size=(414, 125), seed=2))
    scene = world.scene(1)
    colours: dict[int, list[np.ndarray]] = {}
    heights: dict[int, list[np.ndarray]] = {}
    cam = world.cameras[2]
    for k in range(0, 20, 5):
        t = k * 0.1
        frame = cam.render(scene, t)
        origin = scene.velo_position(t, world.rig.velo_height) + cam.centre
        z = origin[2] + frame.depth * cam.grid.d[2]  # world height of each hit
        for lab in (ROAD, SIDEWALK, TERRAIN, VEGETATION, TRUCK, BUILDING):
            m = (frame.label == lab) & (frame.depth > 0)
            if m.sum() > 20:
                colours.setdefault(lab, []).append(_mean_colour(frame.rgb, m))
                heights.setdefault(lab, []).append(z[m])
    for a, b in ((ROAD, SIDEWALK), (TERRAIN, VEGETATION), (TRUCK, BUILDING)):
        assert a in colours and b in colours, (a, b)
        diff = np.abs(np.mean(colours[a], axis=0) - np.mean(colours[b], axis=0)).max()
        assert diff < 30, (a, b, diff)  # on a 0..255 scale
    road_z, side_z = np.concatenate(heights[ROAD]), np.concatenate(heights[SIDEWALK])
    assert np.abs(np.median(road_z)) < 0.01
    assert abs(np.median(side_z) - scene.street.curb_height) < 0.02  # the raised sidewalk (its curb faces are lower)
    assert np.median(np.concatenate(heights[VEGETATION])) > 0.5 > np.abs(np.median(np.concatenate(heights[TERRAIN])))


def test_street_cross_section_varies_per_drive_and_follows_the_seed():
    worlds = {s: World(SynthOptions(out=Path("unused"), size=(64, 32), seed=s)) for s in (0, 1)}
    streets = [worlds[s].scene(d).street for s in (0, 1) for d in (1, 2, 3)]
    assert World(SynthOptions(out=Path("unused"), size=(64, 32), seed=0)).scene(1).street == streets[0]
    for field in ("lane_width", "road_half", "sidewalk_outer", "curb_height", "building_y"):
        assert len({round(getattr(st, field), 4) for st in streets}) == len(streets), field
    assert len({(st.centre_line, st.edge_lines) for st in streets}) >= 3
    for st in streets:
        assert 0.10 <= st.curb_height <= 0.20 and 2.0 <= st.sidewalk_outer - st.road_half <= 4.5
        assert 7.3 <= st.road_half <= 9.3
    # the road edge a camera sees moves: road pixels of the same image row end at different columns
    edges = []
    for s in (0, 1):
        scene = worlds[s].scene(1)
        cam = worlds[s].cameras[2]
        frame = cam.render(scene, 0.0)
        row = frame.label[-6]
        edges.append(int(np.flatnonzero(row == ROAD).max()))
    assert edges[0] != edges[1]


def test_buses_have_their_own_height_paint_and_window_band():
    scene = World(SynthOptions(out=Path("unused"), size=(64, 32), seed=4)).scene(1)
    p = scene.prims
    paints = np.array(BUS_PAINTS)
    facades = np.array(FACADES)
    for inst in np.unique(p.instance[p.label == BUS]):
        parts = np.flatnonzero((p.label == BUS) & (p.instance == inst))
        top = p.params[parts, 5].max()
        assert 2.9 <= top <= 3.25
        glass = [k for k in parts if np.allclose(p.albedo[k], GLASS[0])]
        body = [k for k in parts if k not in glass]
        assert len(glass) == 1 and len(body) == 1
        assert np.abs(paints - p.albedo[body[0]]).max(axis=1).min() < 0.1  # a bus paint, not a facade
        assert np.abs(facades - p.albedo[body[0]]).max(axis=1).min() > 0.1
    trucks = np.flatnonzero(p.label == TRUCK)
    assert p.params[trucks, 5].max() >= 3.4  # the cargo boxes: taller, facade-coloured (truck/building look alike)
    for inst in np.unique(p.instance[trucks]):
        cargo = trucks[p.instance[trucks] == inst][0]
        assert np.abs(facades - p.albedo[cargo]).max(axis=1).min() < 0.1
