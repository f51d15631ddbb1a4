"""Where a data directory lives: a local folder, or an object-store URL `s3://bucket/prefix`.

An S3 location is configured by the standard AWS environment (nothing crowd-pbd specific):
- endpoint: `AWS_ENDPOINT_URL_S3`, else `AWS_ENDPOINT_URL` (an S3-compatible server: MinIO,
  Ceph, moto, ...), else AWS itself;
- credentials: boto3's chain (`AWS_ACCESS_KEY_ID` / `AWS_SECRET_ACCESS_KEY` /
  `AWS_SESSION_TOKEN`, `AWS_PROFILE` and the shared files);
- region: `AWS_REGION`, else `AWS_DEFAULT_REGION`, else `us-east-1`;
- `PBD_S3_MAX_ATTEMPTS` (default 3) and `PBD_S3_CONNECT_TIMEOUT_S` (default 5): how hard a
  client tries before an unreachable endpoint is an error.

Every failure to reach or use the bucket is an `ObjectStoreError` (exit 2) naming the URL.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Final

from pbd_model.errors import PbdError

__all__ = ["ObjectStoreError", "S3Location", "describe_failure", "is_object_url", "parse_location"]

# S3's bucket naming rules (3-63 characters, lower case letters, digits, dots and hyphens,
# starting and ending with a letter or digit)
_BUCKET_RE: Final = re.compile(r"^[a-z0-9][a-z0-9.-]{1,61}[a-z0-9]$")
_SEGMENT_RE: Final = re.compile(r"^[A-Za-z0-9._=+@,-]+$")  # a key segment this store writes
_SCHEME_RE: Final = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*://")


class ObjectStoreError(PbdError):
    """The object store cannot be used: a malformed URL, an unreachable endpoint, missing
    credentials, no permission. The message names the URL; nothing of the operation was
    written (an orphan data object may remain: readers never see it, see `objectlog`)."""

    exit_code = 2


def is_object_url(value: str | os.PathLike[str] | None) -> bool:
    """True for anything that looks like a URL (`s3://...`, also a malformed or unsupported
    one, so that it is refused rather than taken for a folder named `s3:`)."""
    return isinstance(value, str) and bool(_SCHEME_RE.match(value))


@dataclass(frozen=True)
class S3Location:
    """`s3://bucket/prefix`: the data directory is every key under `prefix/`."""

    bucket: str
    prefix: str  # without leading or trailing slash; '' for the bucket's root

    @property
    def url(self) -> str:
        return f"s3://{self.bucket}/{self.prefix}" if self.prefix else f"s3://{self.bucket}"

    def __str__(self) -> str:
        return self.url

    def key(self, rel: str) -> str:
        """The object key of a path relative to the data directory."""
        return f"{self.prefix}/{rel}" if self.prefix else rel

    def rel(self, key: str) -> str:
        return key[len(self.prefix) + 1:] if self.prefix else key

    def uri(self, rel: str) -> str:
        return f"s3://{self.bucket}/{self.key(rel)}"

    def __truediv__(self, rel: str) -> str:  # `location / "derived"` reads like a Path
        return self.uri(rel)

    # ------------------------------------------------------------------ clients

    @property
    def endpoint(self) -> str | None:
        return os.environ.get("AWS_ENDPOINT_URL_S3") or os.environ.get("AWS_ENDPOINT_URL") or None

    @property
    def region(self) -> str:
        return os.environ.get("AWS_REGION") or os.environ.get("AWS_DEFAULT_REGION") or "us-east-1"

    def where(self) -> str:
        """The URL and the endpoint, for messages."""
        return f"{self.url} (endpoint {self.endpoint or 'AWS default'})"

    @cached_property
    def _session(self):
        import boto3

        return boto3.session.Session()

    @cached_property
    def client(self):
        """A boto3 S3 client for this location (one per location object, thread-safe)."""
        from botocore.config import Config

        attempts = int(os.environ.get("PBD_S3_MAX_ATTEMPTS", "3"))
        timeout = float(os.environ.get("PBD_S3_CONNECT_TIMEOUT_S", "5"))
        config = Config(retries={"max_attempts": attempts, "mode": "standard"},
                        connect_timeout=timeout, read_timeout=60, max_pool_connections=16)
        return self._session.client("s3", endpoint_url=self.endpoint, region_name=self.region,
                              config=config)

    def storage_options(self) -> dict[str, str]:
        """polars' `storage_options` for this location (same endpoint and credentials)."""
        creds = self._session.get_credentials()
        if creds is None:
            raise ObjectStoreError(f"{self.where()}: no AWS credentials (set AWS_ACCESS_KEY_ID "
                                   "and AWS_SECRET_ACCESS_KEY, or AWS_PROFILE)")
        frozen = creds.get_frozen_credentials()
        opts = {"aws_access_key_id": frozen.access_key, "aws_secret_access_key": frozen.secret_key,
                "aws_region": self.region}
        if frozen.token:
            opts["aws_session_token"] = frozen.token
        if self.endpoint:
            opts["aws_endpoint_url"] = self.endpoint
            if self.endpoint.startswith("http://"):
                opts["aws_allow_http"] = "true"
        return opts


def parse_location(value: str | os.PathLike[str]) -> Path | S3Location:
    """A local folder (`Path`) or an `S3Location`.

    Raises:
        ObjectStoreError: a URL that is not `s3://<bucket>[/<prefix>]` with a valid bucket name
            and key segments (names the URL and what is wrong).
    """
    if not is_object_url(value):
        return Path(value)
    url = str(value)
    scheme, _, rest = url.partition("://")
    problems = []
    if scheme != "s3":
        problems.append(f"scheme {scheme!r} is not supported (only s3://)")
    if "?" in rest or "#" in rest:
        problems.append("a query or fragment is not allowed")
    bucket, _, prefix = rest.partition("/")
    prefix = prefix.rstrip("/")
    if not _BUCKET_RE.match(bucket) or ".." in bucket:
        problems.append(f"bucket {bucket!r} is not a valid S3 bucket name (3-63 characters: "
                        "lower-case letters, digits, '.', '-')")
    for seg in prefix.split("/") if prefix else []:
        if seg in ("", ".", "..") or not _SEGMENT_RE.match(seg):
            problems.append(f"prefix segment {seg!r} is not allowed (letters, digits, ._=+@,-)")
            break
    if problems:
        raise ObjectStoreError(f"data directory {url!r} is not a valid object-store URL "
                               f"(s3://<bucket>[/<prefix>]): {'; '.join(problems)}")
    return S3Location(bucket, prefix)


def describe_failure(loc: S3Location, err: BaseException, doing: str) -> ObjectStoreError:
    """An `ObjectStoreError` naming the URL for a botocore failure while `doing` something."""
    from botocore import exceptions as bx

    where = loc.where()
    if isinstance(err, bx.NoCredentialsError | bx.PartialCredentialsError):
        why = ("no AWS credentials (set AWS_ACCESS_KEY_ID and AWS_SECRET_ACCESS_KEY, or "
               "AWS_PROFILE)")
    elif isinstance(err, bx.EndpointConnectionError | bx.ConnectTimeoutError | bx.ConnectionError):
        why = f"the endpoint cannot be reached ({err}; set AWS_ENDPOINT_URL to the right server)"
    elif isinstance(err, bx.ClientError):
        code = err.response.get("Error", {}).get("Code", "?")
        status = err.response.get("ResponseMetadata", {}).get("HTTPStatusCode")
        if code in ("AccessDenied", "403", "Forbidden", "AllAccessDisabled") or status == 403:
            why = f"access denied ({code}): the credentials may not {doing} there"
        elif code in ("NoSuchBucket", "404") and "bucket" in str(err).lower():
            why = f"the bucket {loc.bucket!r} does not exist"
        elif code in ("InvalidAccessKeyId", "SignatureDoesNotMatch"):
            why = f"the credentials are not accepted ({code})"
        else:
            why = f"{code}: {err.response.get('Error', {}).get('Message', err)}"
    else:
        why = str(err) or type(err).__name__
    return ObjectStoreError(f"cannot {doing} {where}: {why}; nothing was written")
