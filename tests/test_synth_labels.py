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
