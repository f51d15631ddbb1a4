"""The one Dagster `Definitions` of crowd-pbd: the analysis assets and their checks, a job that
materializes everything, the `new_events` sensor, and the resources, chosen here only.

- Resources: `store` is the event store and derived tables under the data directory
  (`--data`, else `$PBD_DATA`, else `./data`); `robots` the robot models and reachability engine;
  `dask` where the reachability matrix computes (`$PBD_DASK`, pipelines.compute: in process by
  default, a local Dask cluster or a scheduler address).
- `materialize_everything` targets every asset; run it over the partition range of all actions
  (`run_tags_for_actions`), which is what the sensor and `pbd materialize` do.
- `new_events` compares the store's high-water mark (largest committed `seq`) with its cursor.
  When events arrived, it registers actions it has not seen as partitions and requests one run
  of the assets those event types affect and everything downstream of them; otherwise it skips.

`make ui` runs `dagster dev` (the module comes from `[tool.dagster]` in pyproject.toml) with
`DAGSTER_HOME` = `<data>/.dagster` unless set, the instance `pbd materialize` uses too
(`instance_for`); `dagster definitions validate` checks this module. The job runs in one process
(`in_process_executor`): the graph is a chain whose steps mostly wait on each other, and a
process per step would import polars, pinocchio and rerun again for each of the 17 steps (several
seconds each on the 2-core machine), while the assets already release their memory between steps.
Each asset's `code_version` is a hash of the source of the module defining it (a changed module
makes its assets stale in the UI); its kinds name the compute library and the storage (parquet,
rerun files, html).
"""

import hashlib
import inspect
import os
from collections.abc import Iterable, Mapping, Sequence

import dagster as dg
from dagster import SensorEvaluationContext

from assets import tables
from assets.checks import ALL_CHECKS
from assets.defs import ACTION_PARTITIONS, ALL_ASSETS, EVENTS
from assets.lineage import lineage
from assets.partitions import ACTION_PARTITIONS_NAME, instance_for, register_partitions, sync_partitions
from assets.recordings import recordings_asset
from assets.report import report
from pbd_model.errors import PbdError, did_you_mean
from pipelines.compute import DaskResource
from pipelines.paths import resolve_data_dir
from pipelines.resources import EventStoreResource, RobotsResource
from pipelines.store.location import S3Location

__all__ = [
    "AFFECTED_BY_EVENT_TYPE",
    "ASSETS",
    "JOB_NAME",
    "affected_assets",
    "build_definitions",
    "defs",
    "instance_for",
    "register_partitions",
    "resolve_selection",
    "run_tags_for_actions",
    "sync_partitions",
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
    # the crowd task on the web (pbd serve)
    "EditReverted": ("demonstrations", "adaptation_effort"),
    "TaskSkipped": ("worker_times",),
    "QuestionnaireTextAnswered": ("questionnaire_summary",),
    "StudyPublished": ("report",),
    "WebSessionEntered": (),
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
    names = {k.to_user_string() for a in ASSETS for k in a.keys}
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
        known = list(context.instance.get_dynamic_partitions(ACTION_PARTITIONS_NAME))
        new = [a for a in store.action_ids() if a not in known]
        selection = affected_assets(types)
        tags = {"crowd_pbd/events": f"{cursor + 1}-{hwm}"}
        partitioned = {"reachability", "step_reachability"}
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


def _code_versions() -> dict[str, str]:
    """Asset name -> a hash of the source of the module that defines it."""
    out = {}
    for a in ASSETS:
        module = inspect.getmodule(getattr(a, "op", None) and a.op.compute_fn.decorated_fn)
        source = inspect.getsource(module) if module is not None else ""
        digest = hashlib.sha1(source.encode("utf-8")).hexdigest()[:12]
        out.update({k.to_user_string(): digest for k in a.keys})
    return out


def _documented(spec: dg.AssetSpec) -> dg.AssetSpec:
    """The table's description and column schema from assets/tables.py (docs/tables.md), the
    code version, and parquet as the storage kind of every derived table."""
    name = spec.key.to_user_string()
    if name == EVENTS.key.to_user_string():
        return spec
    spec = spec.replace_attributes(code_version=_CODE_VERSIONS.get(name))
    if name not in {t.name for t in tables.TABLES}:
        return spec
    return spec.replace_attributes(description=tables.description(name)).merge_attributes(
        metadata={"dagster/column_schema": tables.column_schema(name)}, kinds={"parquet"}
    )


def resolve_selection(defs: dg.Definitions, select: Sequence[str]) -> list[str]:
    """Asset names of a `--select`: Dagster's selection syntax (`reachability+`, `+coverage`,
    `group:analyses`, `key:"a" or key:"b"`), several arguments or comma-separated parts OR-ed.

    Raises:
        PbdError: a part that does not parse or matches no asset (naming it and the known assets).
    """
    graph = defs.resolve_asset_graph()
    known = sorted(k.to_user_string() for k in graph.get_all_asset_keys())
    out: set[str] = set()
    parts = [p.strip() for arg in select for p in arg.split(",") if p.strip()]
    for part in parts:
        try:
            keys = dg.AssetSelection.from_string(part).resolve(graph)
        except Exception as err:  # Dagster's parse and subset errors have no common base
            why = str(err).splitlines()[0] if str(err) else type(err).__name__
            raise PbdError(f"--select {part!r}: {why}; {did_you_mean(part.strip('+*'), known)}"
                           f"known assets: {', '.join(known)}") from err
        if not keys:
            raise PbdError(f"--select {part!r} matches no asset; {did_you_mean(part.strip('+*'), known)}"
                           f"known assets: {', '.join(known)}")
        out.update(k.to_user_string() for k in keys)
    # an asset made together with others (`reachability_matrix`: reachability and
    # step_reachability from one pass) brings them along: Dagster cannot run a part of it
    for a in ASSETS:
        names = {k.to_user_string() for k in a.keys}
        if len(names) > 1 and not a.can_subset and names & out:
            out |= names
    return sorted(out - {EVENTS.key.to_user_string()})


def build_definitions(data_dir: str | os.PathLike[str] | S3Location | None = None) -> dg.Definitions:
    """The Definitions with the store rooted at `data_dir` (`--data`, `$PBD_DATA`, `./data`)."""
    root = resolve_data_dir(data_dir).resolve()  # a folder, or an s3:// S3Location (as is)
    job = dg.define_asset_job(
        JOB_NAME,
        selection=dg.AssetSelection.all(),
        description="Materialize every analysis.",
        executor_def=dg.in_process_executor,
    )
    return dg.Definitions(
        assets=dg.map_asset_specs(_documented, [EVENTS, *ASSETS]),
        asset_checks=ALL_CHECKS,
        jobs=[job],
        sensors=[_new_events_sensor(job)],
        resources={
            "store": EventStoreResource(data_dir=str(root)),
            "robots": RobotsResource(),
            "dask": DaskResource.from_env(),
        },
    )


_CODE_VERSIONS = _code_versions()
defs = build_definitions()
