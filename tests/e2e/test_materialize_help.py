"""`pbd materialize`'s default selection is the Dagster job's, and its help says so."""

from __future__ import annotations

import pytest

from pbd.cli import build_parser


def test_the_default_selection_is_every_asset_of_the_job_and_the_help_says_so(capsys):
    from assets.definitions import JOB_NAME, build_definitions

    parser = build_parser()
    with pytest.raises(SystemExit):
        parser.parse_args(["materialize", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "every asset of the Dagster job materialize_everything" in text and "recordings included" in text
    job = build_definitions("data").resolve_job_def(JOB_NAME)
    in_job = {k.to_user_string() for k in job.asset_layer.executable_asset_keys}
    assert "recordings" in in_job


def test_the_demo_prints_where_the_seed_recordings_are_and_how_to_open_them(tmp_path):
    import polars as pl

    from pbd.commands.materialize import recording_lines

    (tmp_path / "derived").mkdir()
    pl.DataFrame(
        {
            "recording_id": ["seed/1/Action1", "experiment7/Action4", "x"],
            "kind": ["seed", "fix", "execution"],
            "status": ["written", "written", "skipped"],
            "path": ["recordings/seed/1/Action1.rrd", "recordings/experiment7/Action4.rrd", None],
            "bytes": [150_000, 200_000, None],
        }
    ).write_parquet(tmp_path / "derived" / "recordings.parquet")
    lines = recording_lines(tmp_path)
    assert lines[0].startswith("recordings:    2 rerun files (0.3 MB)")
    assert f"  seed/1/Action1: rerun {tmp_path / 'recordings/seed/1/Action1.rrd'}" in lines
    assert not any("experiment7" in line for line in lines[1:-1])  # only the seeds are listed
    assert "pbd replay" in lines[-1] and "--spawn" in lines[-1]
