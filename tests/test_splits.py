import pytest

from depthseg.data.splits import parse_ratio, split_by_drive, split_by_frame
from depthseg.errors import DepthsegError


def test_parse_ratio():
    assert parse_ratio("6:1") == (6, 1)
    for bad in ("6", "a:b", "0:1", "6:-1"):
        with pytest.raises(DepthsegError, match="--ratio"):
            parse_ratio(bad)


def test_frame_split_is_deterministic_and_six_to_one():
    ids = [f"{i:06d}_10" for i in range(140)]
    train, val = split_by_frame(ids, (6, 1), seed=3)
    assert (len(train), len(val)) == (120, 20)
    assert sorted(train + val) == ids and not set(train) & set(val)
    assert split_by_frame(list(reversed(ids)), (6, 1), seed=3) == (train, val)
    assert split_by_frame(ids, (6, 1), seed=4) != (train, val)


def test_drive_split_keeps_drives_whole_and_hits_the_ratio():
    sizes = {"d0": 30, "d1": 25, "d2": 20, "d3": 17, "d4": 13, "d5": 10, "d6": 9, "d7": 8, "d8": 6, "d9": 2}
    groups = {d: [f"{d}_{k}" for k in range(n)] for d, n in sizes.items()}
    total = sum(sizes.values())  # 140 -> 20 val frames wanted
    for seed in range(5):
        train, val = split_by_drive(groups, (6, 1), seed)
        assert len(train) + len(val) == total
        assert len(val) == 20  # reachable exactly (e.g. 20, or 10 + 8 + 2)
        for frames in groups.values():
            sides = {f in val for f in frames}
            assert len(sides) == 1, "a drive is in both splits"
        assert split_by_drive(groups, (6, 1), seed) == (train, val)
    assert len({tuple(split_by_drive(groups, (6, 1), s)[1]) for s in range(10)}) > 1  # the seed matters


def test_drive_split_with_one_drive_and_with_two():
    train, val = split_by_drive({"a": ["1", "2"]}, (6, 1), 0)
    assert (train, val) == (["1", "2"], [])
    train, val = split_by_drive({"a": ["1"] , "b": ["2", "3", "4"]}, (6, 1), 0)
    assert val == ["1"] and train == ["2", "3", "4"]  # both sides non-empty when two drives exist


def test_drive_names_and_lists(tmp_path):
    from depthseg.data.splits import drive_name, parse_drive_list

    assert drive_name("2011_09_26_drive_0005") == "2011_09_26_drive_0005_sync"
    assert drive_name("2011_09_26_drive_0005_sync") == "2011_09_26_drive_0005_sync"
    assert parse_drive_list("2011_09_26_drive_0013,2011_09_26_drive_0005_sync, 2011_09_26_drive_0013") == [
        "2011_09_26_drive_0005_sync", "2011_09_26_drive_0013_sync"]
    f = tmp_path / "drives.txt"
    f.write_text("# validation\n2011_10_03_drive_0047_sync\n\n")
    assert parse_drive_list(f"@{f}") == ["2011_10_03_drive_0047_sync"]
    for bad in ("../etc", ",", "2011_09_26_drive_5"):
        with pytest.raises(DepthsegError, match="--val-drives"):
            parse_drive_list(bad)
    with pytest.raises(DepthsegError, match="--val-drives file not found"):
        parse_drive_list(f"@{tmp_path / 'missing.txt'}")


def test_dc_val_drives_from_the_annotated_folder_or_the_published_list(tmp_path):
    from depthseg.data.splits import DC_VAL_DRIVES, dc_val_drives

    assert len(DC_VAL_DRIVES) == 13 and dc_val_drives(None) == list(DC_VAL_DRIVES)
    with pytest.raises(DepthsegError, match="val folder not found"):
        dc_val_drives(tmp_path)
    (tmp_path / "val" / "2011_09_26_drive_0002_sync").mkdir(parents=True)
    (tmp_path / "val" / "README").mkdir()
    assert dc_val_drives(tmp_path) == ["2011_09_26_drive_0002_sync"]


def test_preferring_puts_the_preferred_drives_in_val_then_fills_up_to_the_ratio():
    from depthseg.data.splits import split_preferring

    groups = {"a": list("abcdefgh"), "b": ["b1", "b2"], "c": ["c1"], "d": ["d1", "d2", "d3", "d4"],
              "e": ["e1", "e2", "e3", "e4", "e5"]}  # 20 frames; 1:1 wants 10 in val
    train, val = split_preferring(groups, ["c", "zz"], (1, 1), seed=0)
    assert "c1" in val and len(val) == 10 and sorted(train + val) == sorted(f for v in groups.values() for f in v)
    assert split_preferring(groups, ["c"], (1, 1), seed=0) == (train, val)
    # preferred drives beyond the ratio all stay in val; nothing is added
    train, val = split_preferring(groups, ["a", "e"], (6, 1), seed=0)
    assert sorted(val) == sorted(groups["a"] + groups["e"])
    # the fill-up never takes every remaining drive
    train, val = split_preferring({"p": ["p1"], "x": ["x1"], "y": ["y1"]}, ["p"], (1, 10), seed=0)
    assert train


def test_drive_folds_partition_the_drives_with_balanced_frames():
    from depthseg.data.splits import drive_folds

    sizes = {"d0": 30, "d1": 25, "d2": 20, "d3": 17, "d4": 13, "d5": 10, "d6": 9, "d7": 8, "d8": 6, "d9": 2}
    groups = {d: [f"{d}_{k}" for k in range(n)] for d, n in sizes.items()}
    folds = drive_folds(groups, 5, seed=0)
    assert sorted(d for f in folds for d in f) == sorted(sizes)
    counts = [sum(sizes[d] for d in f) for f in folds]
    assert max(counts) - min(counts) <= 6, counts
    assert drive_folds(groups, 5, seed=0) == folds
    with pytest.raises(DepthsegError, match="at most 10 folds"):
        drive_folds(groups, 11, 0)
    with pytest.raises(DepthsegError, match="at least 2"):
        drive_folds(groups, 1, 0)


def test_shards_partition_the_frames_whatever_their_order():
    from depthseg.data.splits import parse_shard, shard_frames

    ids = [f"{i:06d}_10" for i in range(23)]
    shards = [shard_frames(ids, k, 4) for k in range(1, 5)]
    assert sorted(f for s in shards for f in s) == ids
    assert {len(s) for s in shards} == {5, 6}
    assert shard_frames(list(reversed(ids)), 2, 4) == shards[1]
    assert parse_shard("3/4") == (3, 4) and parse_shard("1/1") == (1, 1)
    for bad in ("0/4", "5/4", "1", "a/b", "1/0", "-1/4"):
        with pytest.raises(DepthsegError, match="--shard"):
            parse_shard(bad)


def test_parse_ratio_with_a_test_part():
    assert parse_ratio("6:1:2") == (6, 1, 2) and parse_ratio("6:1:0") == (6, 1, 0)
    for bad in ("6:1:x", "6:1:2:3", "6:1:-2", "0:1:1"):
        with pytest.raises(DepthsegError, match="--ratio"):
            parse_ratio(bad)


def _best_reachable(sizes, target):
    from itertools import combinations

    sums = {sum(c) for r in range(1, len(sizes) + 1) for c in combinations(sizes, r)}
    return min(abs(s - target) for s in sums)


def test_test_drives_come_first_then_val_among_the_others_closest_to_the_ratio():
    from depthseg.data.splits import pick_test_drives

    sizes = {"d0": 30, "d1": 25, "d2": 20, "d3": 17, "d4": 13, "d5": 10, "d6": 9, "d7": 8, "d8": 6, "d9": 2}
    groups = {d: [f"{d}_{k}" for k in range(n)] for d, n in sizes.items()}
    tests = set()
    for seed in range(5):
        test_drives = pick_test_drives(groups, (6, 1, 2), seed, keep=2)
        assert sum(sizes[d] for d in test_drives) == 31  # 140 * 2 / 9, reachable exactly
        rest = {d: v for d, v in groups.items() if d not in test_drives}
        train, val = split_by_drive(rest, (6, 1, 2), seed, total=140)
        # val: the count closest to 140 / 9 = 16 that the other drives reach
        assert abs(len(val) - 16) == _best_reachable([sizes[d] for d in rest], 16)
        test = [f for d in test_drives for f in groups[d]]
        assert len(train) + len(val) + len(test) == 140 and train and val
        for frames in groups.values():
            assert len({"train" if f in train else "val" if f in val else "test" for f in frames}) == 1
        assert pick_test_drives(groups, (6, 1, 2), seed, keep=2) == test_drives
        tests.add(tuple(test_drives))
    assert len(tests) > 1  # the seed matters


def test_test_drives_leave_the_other_splits_a_drive_or_refuse():
    from depthseg.data.splits import pick_test_drives

    groups = {"a": ["a1"], "b": ["b1", "b2"], "c": ["c1", "c2", "c3"]}
    for seed in range(4):  # 10 of 12 parts to test, yet val and train keep a drive each
        assert len(pick_test_drives(groups, (1, 1, 10), seed, keep=2)) == 1
    assert len(pick_test_drives(groups, (1, 1, 1), 0, exclude=["c"], keep=1)) == 1
    with pytest.raises(DepthsegError, match="train and test need at least 2 drives .* besides the validation"):
        pick_test_drives(groups, (1, 1, 1), 0, exclude=["c", "b"], keep=1)
    with pytest.raises(DepthsegError, match=r"--ratio 1:1:1: train, val and test need at least 3 drives with "
                                            r"matched frames, found 2"):
        pick_test_drives({"a": ["a1"], "b": ["b1"]}, (1, 1, 1), 0, keep=2)


def test_three_way_frame_split():
    from depthseg.data.splits import split_frames_with_test

    ids = [f"{i:06d}_10" for i in range(140)]
    train, val, test = split_frames_with_test(ids, (6, 1, 2), seed=3)
    assert (len(train), len(val), len(test)) == (93, 16, 31)
    assert sorted(train + val + test) == ids and len(set(train) | set(val) | set(test)) == 140
    assert split_frames_with_test(list(reversed(ids)), (6, 1, 2), seed=3) == (train, val, test)
    assert split_frames_with_test(ids, (6, 1), seed=3) == (*split_by_frame(ids, (6, 1), seed=3), [])
    assert [len(s) for s in split_frames_with_test(ids[:3], (1, 1, 10), seed=0)] == [1, 1, 1]
