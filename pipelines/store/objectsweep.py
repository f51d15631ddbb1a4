"""Orphan data objects of the object-store log (`objectlog`), and their safe removal.

A writer killed after uploading a batch's data objects but before its commit record (or one
whose claim's outcome stayed unknown and never landed) leaves objects no record names:
orphans. Readers never open them (they read only what a record names), so they cost only
storage; `sweep` removes them. An unnamed data object is one of two kinds:

- **dead**: its first seq F is at most the head, and the record that starts at F (records are
  gap-free: exactly one does) does not name it. Its writer planned it as the batch after seq
  F-1, so the only record number it could ever claim is that record's, which exists and is
  never replaced: the object can never become part of the log. Removed whatever its age.
- **pending**: F is past the head. Its writer may still be about to claim the next record (a
  batch in flight), so it is removed only when it is older than `grace_s` (default 1 h) by the
  server's clock (its LastModified against the listing's `Date`). A writer never claims a batch
  whose first data object is older than `objectlog.MAX_CLAIM_DELAY_S` (a tenth of the default
  grace), by its own monotonic clock just before the claim: it deletes its objects and plans
  again. So a pending object swept after the grace belongs to a writer that was stopped for
  more than that between its check and its claim request (SIGSTOP exactly there; botocore's
  own retries are bounded: PBD_S3_MAX_ATTEMPTS x (connect 5 s + read 60 s)). Choose `grace_s`
  far above any stall the deployment can have.

The listing is taken after the records are read, and the records are read again before
deleting: an object named by a record that landed meanwhile is kept. Commit records are never
touched. Write probes (`store/probes/`, `ObjectStore.probe_write`) older than the grace go too.
"""

from __future__ import annotations

import email.utils
import re
from dataclasses import dataclass, field
from datetime import datetime

from pipelines.store.location import describe_failure
from pipelines.store.objectlog import PROBES_PREFIX, ObjectStore

__all__ = ["DEFAULT_GRACE_S", "SweepReport", "sweep_orphans"]

DEFAULT_GRACE_S = 3600.0
_DATA_RE = re.compile(r"^events/event_type=[^/]+/part-(\d{12})-(\d{12})-[0-9a-f]{16}\.parquet$")


@dataclass
class SweepReport:
    """What a sweep found and did (keys relative to the data directory)."""

    head: int
    named: int  # data objects some record names (kept)
    dead: list[str] = field(default_factory=list)  # unnamed, can never be committed
    pending: list[str] = field(default_factory=list)  # unnamed, past the head, older than grace
    young: list[str] = field(default_factory=list)  # unnamed, past the head, within grace: kept
    probes: list[str] = field(default_factory=list)  # stale write probes
    foreign: list[str] = field(default_factory=list)  # under events/ but not this protocol's: kept
    removed: int = 0
    bytes_removed: int = 0


def _listing(store: ObjectStore, prefix: str) -> tuple[list[tuple[str, datetime, int]], datetime]:
    """(rel key, LastModified, size) of every object under `prefix`, and the server's clock."""
    from botocore import exceptions as bx

    loc = store.location
    out: list[tuple[str, datetime, int]] = []
    now: datetime | None = None
    try:
        for page in loc.client.get_paginator("list_objects_v2").paginate(
                Bucket=loc.bucket, Prefix=loc.key(prefix)):
            date = page.get("ResponseMetadata", {}).get("HTTPHeaders", {}).get("date")
            if date and now is None:
                now = email.utils.parsedate_to_datetime(date)
            out += [(loc.rel(o["Key"]), o["LastModified"], int(o.get("Size", 0)))
                    for o in page.get("Contents", [])]
    except (bx.BotoCoreError, bx.ClientError) as err:
        raise describe_failure(loc, err, "list") from None
    if now is None:
        raise describe_failure(loc, RuntimeError("the listing carried no Date header"), "list")
    return out, now


def sweep_orphans(store: ObjectStore, *, grace_s: float = DEFAULT_GRACE_S,
                  dry_run: bool = False) -> SweepReport:
    """Find (and unless `dry_run`, delete) the orphan data objects and stale probes (module
    docstring: which are safe to delete and why).

    Raises:
        ObjectStoreError: the bucket cannot be listed or an object not deleted (what was deleted
            before stays deleted: each was an orphan).
    """
    if grace_s < 0:
        raise ValueError(f"grace_s={grace_s}: must be >= 0")
    records = store.records()
    objects, now = _listing(store, "events/")
    probes, _ = _listing(store, PROBES_PREFIX)
    named = {rel for c in records for rel in c.files}
    head = records[-1].last if records else 0
    report = SweepReport(head=head, named=0)
    sizes: dict[str, int] = {}
    for rel, modified, size in objects:
        if rel in named:
            report.named += 1
            continue
        m = _DATA_RE.match(rel)
        if m is None:
            report.foreign.append(rel)
            continue
        first = int(m.group(1))
        sizes[rel] = size
        if first <= head:  # the record starting at `first` exists and does not name it (or
            report.dead.append(rel)  # none starts there: no writer of this protocol wrote it)
        elif (now - modified).total_seconds() > grace_s:
            report.pending.append(rel)
        else:
            report.young.append(rel)
    for rel, modified, size in probes:
        if (now - modified).total_seconds() > grace_s:
            report.probes.append(rel)
            sizes[rel] = size
    doomed = report.dead + report.pending + report.probes
    if dry_run or not doomed:
        return report
    again = {rel for c in store.records() for rel in c.files}  # a record that landed meanwhile
    loc = store.location
    for rel in doomed:
        if rel in again:
            continue
        store._call("delete from", loc.client.delete_object, Bucket=loc.bucket, Key=loc.key(rel))
        report.removed += 1
        report.bytes_removed += sizes.get(rel, 0)
    return report
