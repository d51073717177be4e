"""Run configuration: defaults, overrides, and errors that name the field."""

from __future__ import annotations

import pytest
import yaml

from vimu.core.errors import VimuError
from vimu.vio.config import dump, load, resolve

BASE = {"dataset": {"path": "/data/x", "format": "asl"}, "imu_source": {"single": "imu3"}}


def test_defaults_and_overrides(tmp_path):
    c = resolve(BASE, ["backend.lag_s=5", "imu_source={virtual: [imu1, imu2]}", "run.duration_s=12"])
    assert c.backend.lag_s == 5.0 and c.source.kind == "virtual" and c.source.imus == ("imu1", "imu2")
    assert c.duration_s == 12.0 and c.noise == "allan" and c.label == "virtual(imu1+imu2)"
    dump(c, tmp_path / "config.resolved.yaml")
    again = yaml.safe_load((tmp_path / "config.resolved.yaml").read_text())
    assert again["backend"]["lag_s"] == 5.0 and again["imu_source"] == {"virtual": ["imu1", "imu2"]}
    assert resolve(again).backend == c.backend
    assert c.align_window_s == 2.0 and c.vio_kwargs()["align_window_s"] == 2.0
    assert resolve(BASE, ["init.align_window_s=null"]).vio_kwargs()["align_window_s"] is None


def test_relative_dataset_path_is_relative_to_the_file(tmp_path):
    (tmp_path / "c.yaml").write_text(yaml.safe_dump({**BASE, "dataset": {"path": "seq", "format": "magpie"}}))
    assert load(tmp_path / "c.yaml").dataset_path == (tmp_path / "seq").resolve()


@pytest.mark.parametrize(
    ("raw", "overrides", "field"),
    [
        ({**BASE, "imu_source": {"virtual": ["imu1"]}}, [], "imu_source"),
        ({**BASE, "imu_source": "imu3"}, [], "imu_source"),
        ({**BASE, "dataset": {"path": "/x", "format": "csv"}}, [], "dataset.format"),
        ({**BASE, "dataset": {"format": "asl"}}, [], "dataset.path"),
        (BASE, ["backend.lagg=3"], "backend.lagg"),
        (BASE, ["run.speed=3"], "run.speed"),
        (BASE, ["noise=bogus"], "noise"),
        ({**BASE, "extra": 1}, [], "extra"),
        (BASE, ["backend.smoother=isam"], "smoother"),
    ],
)
def test_bad_config_names_the_field(raw, overrides, field):
    with pytest.raises(VimuError) as err:
        resolve(raw, overrides)
    assert err.value.field == field
