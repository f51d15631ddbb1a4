"""The static report: every section, embedded images, paper tables, and the simulated label."""

from __future__ import annotations

import re

import polars as pl

from dashboards.report import PAPER, render_report


def _studies(simulated: bool) -> pl.DataFrame:
    return pl.DataFrame({"name": ["s"], "source": ["test"], "simulated": [simulated]})


def test_report_of_the_constructed_study_opens_without_a_server(materialized_study):
    path, _ = materialized_study
    html = (path / "reports" / "index.html").read_text()
    sections = re.findall(r"<section id='(\w+)'>", html)
    assert sections == list(PAPER)
    assert len(re.findall(r"src='data:image/png;base64,", html)) == len(PAPER)
    assert "http://" not in html and "https://" not in html and "<script" not in html
    assert "3.23 (1.02)" in html  # the paper's NASA-TLX mental demand beside our empty table
    assert "QuestionnaireAnswered" in html  # why ours is empty
    assert "SIMULATED" not in html


def test_a_simulated_study_is_labelled_on_the_page_and_every_figure():
    real = render_report(
        {}, studies=_studies(False), questionnaire_reason=None, data_dir="d", high_water_mark=0
    )
    sim = render_report(
        {}, studies=_studies(True), questionnaire_reason=None, data_dir="d", high_water_mark=0
    )
    assert "SIMULATED STUDY" in sim and "SIMULATED STUDY" not in real
    # the banner is drawn into every image, so the images differ
    imgs = lambda h: re.findall(r"base64,([A-Za-z0-9+/=]+)'", h)  # noqa: E731
    assert len(imgs(sim)) == len(PAPER)
    assert all(a != b for a, b in zip(imgs(sim), imgs(real), strict=True))
