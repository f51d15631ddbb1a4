"""`pbd events append|log|compact|sweep`: events in and out as JSON lines (envelope + payload
fields); compaction of the segment files (`pipelines.store.compact`); orphan objects of an
object-store log (`pipelines.store.objectsweep`)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from pbd.commands._options import add_data_option
from pbd_model.errors import PbdError, ValidationError
from pipelines.paths import resolve_data_dir

if TYPE_CHECKING:  # the store and the vocabulary are imported where used: `pbd --help` stays fast
    from pbd_model.events import Envelope

__all__ = ["parse_lines", "register"]

_MAX_REPORTED = 20


def _clip(text: str, limit: int = 300) -> str:
    return text if len(text) <= limit else text[:limit] + f"... ({len(text)} characters)"


def parse_lines(lines: Sequence[tuple[int, str | bytes]]) -> list[Envelope]:
    """Parse numbered JSON lines (UTF-8 bytes or text) into envelopes; raise once with every
    bad line's problems.

    `seq`, `stream_version` and `recorded_at` (what `pbd events log` prints) are output-only:
    the store assigns them, so on input they are ignored; `schema_version` must be this
    store's.

    Raises:
        ValidationError: `line <n>: <field>=<value>: <rule>` for each problem (first 20 lines).
    """
    from pbd_model.events import envelope_from_record

    out: list[Envelope] = []
    errors: list[str] = []
    problems: list = []
    for n, raw in lines:
        try:
            text = raw.decode("utf-8") if isinstance(raw, bytes) else raw
        except UnicodeDecodeError as err:
            errors.append(f"line {n}: not UTF-8 (byte 0x{raw[err.start]:02x} at column "
                          f"{err.start + 1})")
            continue
        try:
            record = json.loads(text)
        except json.JSONDecodeError as err:
            errors.append(f"line {n}: not JSON ({err.msg} at column {err.colno})")
            continue
        except RecursionError:
            errors.append(f"line {n}: not JSON this program reads (nested too deeply)")
            continue
        except ValueError as err:  # e.g. an integer of more than 4300 digits
            errors.append(f"line {n}: not JSON this program reads ({_clip(str(err))})")
            continue
        try:
            out.append(envelope_from_record(record, where=f"line {n}"))
        except ValidationError as err:
            errors.append(_clip(str(err), 2000))
            problems += err.problems
    if errors:
        more = f" (and {len(errors) - _MAX_REPORTED} more bad lines)" if len(errors) > _MAX_REPORTED else ""
        message = "; ".join(errors[:_MAX_REPORTED]) + more + "; nothing of this batch was written"
        raise ValidationError(message, problems)
    return out


def _append(args: argparse.Namespace) -> int:
    path = Path(args.file)
    if args.batch is not None and args.batch < 1:
        raise PbdError(f"--batch {args.batch}: must be >= 1")
    try:
        data = sys.stdin.buffer.read() if args.file == "-" else path.read_bytes()
    except OSError as err:
        raise PbdError(f"cannot read {args.file}: {err.strerror}") from None
    numbered = [(i, line) for i, line in enumerate(data.splitlines(), start=1) if line.strip()]
    size = args.batch or max(len(numbered), 1)
    from pipelines.store.opening import open_store

    with open_store(resolve_data_dir(args.data)) as store:
        for start in range(0, len(numbered), size):
            chunk = numbered[start:start + size]
            envelopes = parse_lines(chunk)
            result = store.append(envelopes, labels=[f"line {n}" for n, _ in chunk])
            if result.appended:
                print(f"committed {result.first_seq} {result.last_seq}", flush=True)
            if result.duplicates:
                print(f"skipped {len(result.duplicates)} duplicate events (already committed)",
                      flush=True)
    _sync_partitions(args.data)
    return 0


def _sync_partitions(data: str | None) -> None:
    """New actions become Dagster partitions at once, not on the sensor's next tick."""
    from assets.partitions import sync_partitions

    sync_partitions(data)


def _log(args: argparse.Namespace) -> int:
    from pbd_model.events import event_type_named, record_of
    from pipelines.store.opening import open_store

    event_type = event_type_named(args.type).event_type if args.type else None
    root = resolve_data_dir(args.data)
    if not root.is_dir():
        raise PbdError(f"data directory {root} does not exist (--data, else $PBD_DATA, else ./data)")
    with open_store(root) as store:
        out = sys.stdout
        for rec in store.read(event_type=event_type, stream=args.stream, as_of=args.as_of):
            out.write(json.dumps(record_of(rec), separators=(",", ":")) + "\n")
    return 0


def _compact(args: argparse.Namespace) -> int:
    from pbd_model.events import event_type_named
    from pipelines.store.location import S3Location

    types = sorted({event_type_named(t).event_type for t in args.type}) if args.type else None
    if args.max_mb <= 0:
        raise PbdError(f"--max-mb {args.max_mb:g}: must be > 0")
    root = resolve_data_dir(args.data)
    if isinstance(root, S3Location):
        raise PbdError(f"{root.url}: compaction works on a local data directory only (its commit "
                       "record needs the local store's lock and renames); the object store's "
                       "log was left as it is")
    if not root.is_dir():
        raise PbdError(f"data directory {root} does not exist (--data, else $PBD_DATA, else ./data)")
    from pipelines.store.compact import compact
    from pipelines.store.log import Store

    t0 = time.perf_counter()
    with Store(root) as store:
        reports = compact(store, types, max_bytes=int(args.max_mb * (1 << 20)))
    shown = [r for r in reports if r.files_before or args.type]
    width = max((len(r.event_type) for r in shown), default=10)
    for r in shown:
        what = (f"{r.merges} merged file{'s' if r.merges != 1 else ''}, {r.events:,} events "
                "rewritten" if r.merges else "nothing to merge")
        left = f", {r.leftovers} merged files left for the next writer" if r.leftovers else ""
        print(f"{r.event_type:<{width}}  files {r.files_before:>6,} -> {r.files_after:<6,} "
              f"bytes {r.bytes_before:>13,} -> {r.bytes_after:<13,} {r.seconds:7.2f} s  "
              f"({what}{left})", flush=True)
    before = sum(r.files_before for r in reports)
    after = sum(r.files_after for r in reports)
    print(f"{'total':<{width}}  files {before:>6,} -> {after:<6,} "
          f"bytes {sum(r.bytes_before for r in reports):>13,} -> "
          f"{sum(r.bytes_after for r in reports):<13,} {time.perf_counter() - t0:7.2f} s")
    return 0


def _sweep(args: argparse.Namespace) -> int:
    from pipelines.store.location import S3Location

    if args.grace_s < 0:
        raise PbdError(f"--grace {args.grace_s:g}: must be >= 0 seconds")
    root = resolve_data_dir(args.data)
    if not isinstance(root, S3Location):
        raise PbdError(f"--data={str(root)!r}: sweep is for an s3:// data directory (a local "
                       "store's next writer removes what a crash left)")
    from pipelines.store.objectlog import ObjectStore
    from pipelines.store.objectsweep import sweep_orphans

    r = sweep_orphans(ObjectStore(root), grace_s=args.grace_s, dry_run=args.dry_run)
    verb = "would remove" if args.dry_run else "removed"
    n = len(r.dead) + len(r.pending) + len(r.probes)
    print(f"{root.url}: head seq {r.head}, {r.named} committed data objects kept; orphans: "
          f"{len(r.dead)} of lost commits, {len(r.pending)} past the head older than "
          f"{args.grace_s:g} s, {len(r.probes)} stale probes; {len(r.young)} younger kept")
    if r.foreign:
        print(f"{len(r.foreign)} objects under events/ not named by this store's protocol were "
              f"kept, e.g. {r.foreign[0]}")
    print(f"{verb} {n if args.dry_run else r.removed} objects"
          + ("" if args.dry_run else f" ({r.bytes_removed:,} bytes)"))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "events", help="append events from JSON lines, print the log as JSON lines, compact its files",
        description="Example: pbd events append --data data --batch 10000 study.jsonl",
    )
    sub = p.add_subparsers(dest="events_command", metavar="{append,log,compact,sweep}")
    a = sub.add_parser(
        "append", help="append JSON lines (one event per line) atomically per batch",
        description=(
            "Example: pbd events append --data data --batch 10000 study.jsonl\n"
            "Each line: envelope fields (event_type, event_id, occurred_at, actor_kind, actor_id, "
            "optional stream_id, expected_version) and the type's payload fields (docs/events.md); "
            "seq, stream_version and recorded_at are output-only (the store assigns them; on "
            "input they are ignored, so `pbd events log` output appends as is). "
            "Prints `committed <first_seq> <last_seq>` after each durable batch; without --batch "
            "the whole file is one atomic batch. Bad input: exit 2 naming line, field and value; "
            "nothing of the failing batch is written."
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    a.add_argument("file", help="a .jsonl file, or - for stdin")
    add_data_option(a)
    a.add_argument("--batch", type=int, help="events per atomic batch (default: the whole file)")
    a.set_defaults(func=_append)
    lg = sub.add_parser(
        "log", help="print events as JSON lines (the form `pbd events append` reads)",
        description="Example: pbd events log --data data --type StepRecorded --stream d-1 --as-of 1200",
    )
    add_data_option(lg)
    lg.add_argument("--type", help="only this event type (StepRecorded or step_recorded) "
                                   "(default: every type)")
    lg.add_argument("--stream", help="only this stream id (default: every stream)")
    lg.add_argument("--as-of", type=int, dest="as_of", metavar="SEQ",
                    help="only events with seq <= SEQ, the log as it was then "
                         "(default: every committed event)")
    lg.set_defaults(func=_log)
    c = sub.add_parser(
        "compact", help="merge each event type's small segment files into few big ones, atomically",
        description=(
            "Example: pbd events compact --data data --type StepRecorded\n"
            "Merges each type's consecutive segment files (one per append) into files of up "
            "to --max-mb of input each, through the store's commit protocol: readers, "
            "--as-of time travel and the duplicate check give the same answers before, "
            "during and after; a kill at any moment leaves every event exactly once. Holds the "
            "store's lock one merged file at a time (appends wait for it, as for another "
            "writer). Prints, per type, files and bytes before -> after and the seconds taken. "
            "A local data directory only: an s3:// one is refused (exit 2)."
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_data_option(c)
    c.add_argument("--type", action="append", metavar="EVENT_TYPE",
                   help="compact only this type (StepRecorded or step_recorded); repeat for "
                        "several (default: every type)")
    c.add_argument("--max-mb", type=float, default=64.0, dest="max_mb", metavar="MB",
                   help="input MiB per merged file at most (default: 64)")
    c.set_defaults(func=_compact)
    sw = sub.add_parser(
        "sweep", help="remove orphan data objects of an s3:// log (batches no commit names)",
        description=(
            "Example: pbd events sweep --data s3://bucket/study --grace 3600 --dry-run\n"
            "A writer killed between uploading a batch and its commit record leaves objects no "
            "record names (readers never see them). Removes those that can never be committed "
            "(their seq range belongs to another writer's record), and those past the head "
            "older than --grace seconds by the server's clock; commit records and named objects "
            "are never touched (pipelines/store/objectsweep.py says why this is safe). An "
            "s3:// data directory only."
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_data_option(sw)
    sw.add_argument("--grace", type=float, default=3600.0, dest="grace_s", metavar="SECONDS",
                    help="keep unnamed objects past the head younger than this (default: 3600)")
    sw.add_argument("--dry-run", action="store_true", help="list, remove nothing")
    sw.set_defaults(func=_sweep)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])
