"""Synthetic datasets of an experiment: chunks of frames on Dask workers give the same files
as `generate_drive` in one process; an interrupted preparation re-renders only what is missing.
"""

from __future__ import annotations

import pytest

from geovo.errors import ConfigError
from geovo.experiment.datasets import (
    MARKER,
    PARTIAL,
    SerialMap,
    drive_config,
    localise_dataset,
    prepare_synthetic,
)
from geovo.experiment.spec import DatasetSpec
from geovo.sim.drive import generate_drive

SYNTH = {"seed": 3, "motion": {"duration_s": 0.4, "length_m": None}}  # 11 frames


def _ds() -> DatasetSpec:
    return DatasetSpec(name="sim", synthetic=SYNTH)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The same drive written by generate_drive in this process."""
    out = tmp_path_factory.mktemp("ref") / "drive"
    generate_drive(out, drive_config(_ds()))
    return out


def same_files(a, b) -> list[str]:
    """Relative names of all files under a; asserts b holds the same bytes for each."""
    names = sorted(str(p.relative_to(a)) for p in a.rglob("*") if p.is_file())
    for n in names:
        assert (b / n).read_bytes() == (a / n).read_bytes(), n
    return names


class CountingMap(SerialMap):
    def __init__(self):
        self.calls = []

    def __call__(self, fn, arg_list):
        self.calls += [a[1][2:4] if len(a[1]) > 2 else "meta" for a in arg_list]
        return super().__call__(fn, arg_list)


def test_chunks_on_two_dask_workers_equal_one_process(tmp_path, reference):
    from distributed import Client, LocalCluster

    from geovo.experiment.runner import RESOURCE, DaskMap

    target = tmp_path / "_datasets" / "sim"
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None, resources={RESOURCE: 1}) as cluster, \
            Client(cluster) as client:
        seen = []
        ds = prepare_synthetic(_ds(), str(target), DaskMap(client, "t"),
                               lambda i, n: seen.append((i, n)), chunk_frames=3)
        pids = client.run(lambda: __import__("os").getpid())
    names = same_files(reference, target)
    assert len([n for n in names if n.startswith("left/")]) == 11
    assert seen[-1] == (11, 11) and len(seen) == 1 + 4 + 1  # start, 4 chunks, meta
    assert (target / MARKER).exists() and not (target / PARTIAL).exists()
    assert ds.path == str(target) and ds.gps == str(target / "gps.gpx")
    assert len(pids) == 2


def test_interrupted_preparation_renders_only_missing_chunks(tmp_path, reference):
    target = tmp_path / "sim"
    first = CountingMap()
    prepare_synthetic(_ds(), str(target), first, chunk_frames=4)
    assert first.calls == ["meta", (0, 4), (4, 8), (8, 11)]
    # a cached drive is reused as it is
    again = CountingMap()
    prepare_synthetic(_ds(), str(target), again, chunk_frames=4)
    assert again.calls == []
    # as if killed while rendering frames 4..7: no marker, the partial stamp, a frame missing
    (target / PARTIAL).write_text((target / MARKER).read_text())
    (target / MARKER).unlink()
    (target / "right" / "000005.png").unlink()
    third = CountingMap()
    prepare_synthetic(_ds(), str(target), third, chunk_frames=4)
    assert third.calls == ["meta", (4, 8)]
    same_files(reference, target)


def test_folder_of_another_configuration_is_refused(tmp_path):
    target = tmp_path / "sim"
    target.mkdir()
    (target / "something.txt").write_text("x")
    with pytest.raises(ConfigError, match="another configuration"):
        prepare_synthetic(_ds(), str(target), SerialMap())


def test_local_dataset_is_left_as_it_is(tmp_path):
    ds = DatasetSpec(name="a", path=str(tmp_path))
    assert localise_dataset(ds) is ds
