"""`pbd bench study --workers N --data DIR`: a kept simulated study is reused (no simulation),
a folder holding another study's events is refused (exit 2, naming it)."""

from __future__ import annotations

import pytest

from pbd.benchmarks import study
from pbd_model.events import StudyDefined
from pipelines.store import Store


def _defined(path, study_id):
    with Store(path) as store:
        store.append([StudyDefined(study_id=study_id, name="x", robot="pr2", source="test", simulated=True)])
    return path


def test_an_empty_or_missing_folder_is_not_a_kept_study(tmp_path):
    assert study.kept_study(tmp_path / "workers-5", 5, 0) is False
    (tmp_path / "workers-5").mkdir()
    assert study.kept_study(tmp_path / "workers-5", 5, 0) is False


def test_the_kept_events_of_the_same_size_and_seed_are_reused(tmp_path):
    data = _defined(tmp_path / "workers-5", "sim-crowd-2014-w5-s3-batch")
    assert study.kept_study(data, 5, 3) is True


@pytest.mark.parametrize(("workers", "seed"), [(50, 3), (5, 0)])
def test_another_studys_events_exit_2_naming_the_folder(tmp_path, capsys, workers, seed):
    data = _defined(tmp_path / "workers-5", "sim-crowd-2014-w5-s3-batch")
    with pytest.raises(SystemExit) as exc:
        study.kept_study(data, workers, seed)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert str(data) in err and "sim-crowd-2014-w5-s3-batch" in err and f"--workers {workers}" in err


def test_the_benchmark_skips_the_simulation_of_a_kept_study(tmp_path, monkeypatch, capsys):
    data = _defined(tmp_path / "workers-5", "sim-crowd-2014-w5-s0-batch")
    (data / "derived").mkdir()
    (data / "derived" / "old.parquet").write_bytes(b"stale")
    steps = []

    def child(args, env_extra=None):
        steps.append(args[0])
        assert not (data / "derived").exists()  # materialized again from the events only
        return {"wall_s": 1.0, "cpu_s": 1.0, "peak_rss_mb": 1.0, "assets": [], "compute": []}

    monkeypatch.setattr(study, "_child", child)
    monkeypatch.setattr(study, "_matrix_pairs", lambda data: 0)
    out = study.run_scale_benchmark([5], seed=0, keep=tmp_path)
    assert steps == ["materialize"]
    assert out["sizes"][0]["simulate"]["reused"] == str(data)
    assert "simulation skipped" in capsys.readouterr().err
    assert (data / "events").is_dir()  # the kept events stay
