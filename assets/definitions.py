"""The one Dagster `Definitions` of crowd-pbd: the analysis assets and their checks, a job that
materializes everything, the `new_events` sensor, and the resources, chosen here only.

- Resources: `store` is the event store and derived tables under the data directory
  (`--data`, else `$PBD_DATA`, else `./data`); `robots` the robot models and reachability engine.
- `materialize_everything` targets every asset; run it over the partition range of all actions
  (`run_tags_for_actions`), which is what the sensor and `pbd materialize` do.
- `new_events` compares the store's high-water mark (largest committed `seq`) with its cursor.
  When events arrived, it registers actions it has not seen as partitions and requests one run
  of the assets those event types affect and everything downstream of them; otherwise it skips.

`make ui` runs `dagster dev -m assets.definitions`; `dagster definitions validate -m
assets.definitions` checks this module.
"""

import os
from collections.abc import Iterable, Mapping
from pathlib import Path

import dagster as dg
from dagster import SensorEvaluationContext

from assets import tables
from assets.defs import ACTION_PARTITIONS, ALL_ASSETS, ALL_CHECKS, EVENTS
from assets.lineage import lineage
from assets.recordings import recordings_asset
from dashboards.report import report
from pipelines.paths import resolve_data_dir
from pipelines.resources import EventStoreResource, RobotsResource

__all__ = [
    "AFFECTED_BY_EVENT_TYPE",
    "ASSETS",
    "JOB_NAME",
    "affected_assets",
    "build_definitions",
    "defs",
    "run_tags_for_actions",
]

JOB_NAME = "materialize_everything"
ASSETS = [*ALL_ASSETS, report, recordings_asset, lineage]
SENSOR_INTERVAL_S = 30  # [s] between high-water-mark polls

# Which assets read an event type directly; everything downstream of them is affected too.
# A type not listed here (a new one) affects every asset.
AFFECTED_BY_EVENT_TYPE: Mapping[str, tuple[str, ...]] = {
    **{
        t: ("demonstrations", "adaptation_effort", "lineage")
        for t in (
            "DemonstrationStarted",
            "StepRecorded",
            "DemonstrationCompleted",
            "StepMoved",
            "StepFrameChanged",
            "StepDuplicated",
            "StepDeleted",
            "StepsReordered",
        )
    },
    "TaskAssigned": ("demonstrations", "confidence_vs_difficulty", "worker_times", "lineage"),
    "ScenarioSampled": ("scenarios",),
    "FixSubmitted": ("score_ranking", "confidence_vs_difficulty"),
    **{
        t: ("worker_times",)
        for t in ("TaskOpened", "WorkerSessionStarted", "WorkerSessionEnded", "InstructionsViewed")
    },
    "ExecutionFinished": ("success_tests", "recordings"),
    "QuestionnaireAnswered": ("questionnaire_summary",),
    "StudyDefined": ("report",),
    "LandmarksObserved": ("report", "recordings"),
}


def _downstream() -> dict[str, set[str]]:
    children: dict[str, set[str]] = {}
    for a in ASSETS:
        for key, deps in a.asset_deps.items():
            for dep in deps:
                children.setdefault(dep.to_user_string(), set()).add(key.to_user_string())
    return children


def affected_assets(event_types: Iterable[str]) -> list[str]:
    """The assets to rematerialize when events of these types arrived (sorted asset names)."""
    names = {a.key.to_user_string() for a in ASSETS}
    roots: set[str] = set()
    for t in event_types:
        roots.update(AFFECTED_BY_EVENT_TYPE.get(t, names))
    children, todo, out = _downstream(), list(roots), set()
    while todo:
        n = todo.pop()
        if n in out:
            continue
        out.add(n)
        todo.extend(children.get(n, ()))
    return sorted(out & names)


def run_tags_for_actions(actions: list[str]) -> dict[str, str]:
    """Run tags selecting every action partition (a range from the first key to the last, in
    the order the instance registered them)."""
    if not actions:
        return {}
    return {
        "dagster/asset_partition_range_start": actions[0],
        "dagster/asset_partition_range_end": actions[-1],
    }


def _new_events_sensor(job) -> dg.SensorDefinition:
    @dg.sensor(
        name="new_events",
        job=job,
        minimum_interval_seconds=SENSOR_INTERVAL_S,
        default_status=dg.DefaultSensorStatus.RUNNING,
        description="Requests the affected assets when the event store's high-water mark moves.",
    )
    def new_events(context: SensorEvaluationContext, store: EventStoreResource):
        cursor = int(context.cursor or 0)
        hwm = store.high_water_mark()
        if hwm <= cursor:
            return dg.SkipReason(f"no new events: high-water mark {hwm}, cursor {cursor}")
        types = store.event_types_since(cursor)
        known = list(context.instance.get_dynamic_partitions(ACTION_PARTITIONS.name))
        new = [a for a in store.action_ids() if a not in known]
        selection = affected_assets(types)
        tags = {"crowd_pbd/events": f"{cursor + 1}-{hwm}"}
        partitioned = {"resolved_poses", "reachability"}
        if known + new:
            tags |= run_tags_for_actions(known + new) if partitioned & set(selection) else {}
        else:  # no action yet: nothing to partition, the per-action assets have nothing to do
            selection = [n for n in selection if n not in partitioned]
        return dg.SensorResult(
            run_requests=[
                dg.RunRequest(
                    run_key=f"events-{cursor + 1}-{hwm}",
                    asset_selection=[dg.AssetKey(n) for n in selection],
                    tags=tags,
                )
            ],
            dynamic_partitions_requests=[ACTION_PARTITIONS.build_add_request(new)] if new else [],
            cursor=str(hwm),
        )

    return new_events


def _documented(spec: dg.AssetSpec) -> dg.AssetSpec:
    """The table's description and column schema from assets/tables.py (docs/tables.md)."""
    name = spec.key.to_user_string()
    if name not in {t.name for t in tables.TABLES}:
        return spec
    return spec.replace_attributes(description=tables.description(name)).merge_attributes(
        metadata={"dagster/column_schema": tables.column_schema(name)}
    )


def build_definitions(data_dir: str | os.PathLike[str] | None = None) -> dg.Definitions:
    """The Definitions with the store rooted at `data_dir` (`--data`, `$PBD_DATA`, `./data`)."""
    root = Path(resolve_data_dir(data_dir)).resolve()
    job = dg.define_asset_job(
        JOB_NAME, selection=dg.AssetSelection.all(), description="Materialize every analysis."
    )
    return dg.Definitions(
        assets=dg.map_asset_specs(_documented, [EVENTS, *ASSETS]),
        asset_checks=ALL_CHECKS,
        jobs=[job],
        sensors=[_new_events_sensor(job)],
        resources={"store": EventStoreResource(data_dir=str(root)), "robots": RobotsResource()},
    )


defs = build_definitions()
