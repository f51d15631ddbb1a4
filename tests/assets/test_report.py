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


# Sentences written for the 2014 study (issue 16, item 7): a report of another study must not say them.
SENTENCES_2014 = (
    "2014 data holds 100 test folders",
    "the public 2014 release holds no questionnaire answers",
    "empty cells of the 2014 files",
    "its file's target, the 2014 protocol",
    "for the 2014 data: the seeds",
    "Scores are the 2014 code's",
    "The 2014 release ships",
)


def test_a_report_of_another_study_speaks_of_that_study(materialized_study):
    path, _ = materialized_study
    html = (path / "reports" / "index.html").read_text()
    said = [s for s in SENTENCES_2014 if s in html]
    assert not said, f"a report of the constructed study says the 2014 study's sentences: {said}"
    assert "these counts are this store's (constructed (test))" in html  # its own test scenarios
    assert "the study (constructed) recorded no questionnaire answers" in html


def test_a_simulated_study_report_names_its_own_test_sets_and_the_2014_one_its_own():
    reach = pl.DataFrame({
        "purpose": ["test"] * 3, "action_id": ["sim/action1"] * 3,
        "scenario_id": ["t1", "t2", "t3"], "is_seed": [True] * 3, "difficulty": [0, 1, 2],
    })
    sim_studies = pl.DataFrame({"study_id": ["sim-crowd"], "name": ["simulated crowd (seed 0)"],
                                "source": ["simulated"], "simulated": [True]})
    from assets.people import NO_QUESTIONNAIRE_REASON
    from dashboards.report import questionnaire_reason_for

    sim = render_report({"reachability": reach}, studies=sim_studies,
                        questionnaire_reason=questionnaire_reason_for(sim_studies, NO_QUESTIONNAIRE_REASON),
                        data_dir="d", high_water_mark=9)
    assert not [s for s in SENTENCES_2014 if s in sim]
    assert "3 test scenarios, 1 of them reachable by the seed" in sim
    assert "simulated crowd (seed 0)" in sim and "recorded no questionnaire answers" in sim
    real = pl.DataFrame({"study_id": ["crowd-pbd-2014"], "name": ["2014"], "source": ["bags"],
                         "simulated": [False]})
    of_2014 = render_report({"reachability": reach}, studies=real,
                            questionnaire_reason=questionnaire_reason_for(real, NO_QUESTIONNAIRE_REASON),
                            data_dir="d", high_water_mark=9)
    assert "2014 data holds 100 test folders" in of_2014  # the 2014 report keeps its own sentences
    assert "the public 2014 release holds no questionnaire answers" in of_2014
