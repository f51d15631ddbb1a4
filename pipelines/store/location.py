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
from functools import lru_cache
from pathlib import Path
from types import SimpleNamespace
from typing import Final

from pbd_model.errors import PbdError

__all__ = ["ObjectStoreError", "S3Location", "describe_failure", "is_object_url", "parse_location",
           "polars_source"]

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


@lru_cache(maxsize=8)
def _client(endpoint: str | None, region: str, attempts: int, timeout: float, _who: tuple):
    """One boto3 S3 client per configuration (thread-safe; creating one costs ~50 ms)."""
    import boto3
    from botocore.config import Config

    config = Config(retries={"max_attempts": attempts, "mode": "standard"},
                    connect_timeout=timeout, read_timeout=60, max_pool_connections=16)
    return boto3.Session().client("s3", endpoint_url=endpoint, region_name=region,
                                          config=config)


@dataclass(frozen=True)
class S3Location:
    """`s3://bucket/prefix`: the data directory is every key under `prefix/`. Also a small
    path-like for one object or folder of it (`location / "derived" / "x.parquet"`), with the
    few `pathlib.Path` methods the data directory's writers use (`is_file`, `read_bytes`,
    `write_bytes`, `unlink`, `stat`, ...); each is one S3 request, and every failure is an
    `ObjectStoreError` naming the URL."""

    bucket: str
    prefix: str  # without leading or trailing slash; '' for the bucket's root

    @property
    def url(self) -> str:
        return f"s3://{self.bucket}/{self.prefix}" if self.prefix else f"s3://{self.bucket}"

    def __str__(self) -> str:
        return self.url

    def key(self, rel: str) -> str:
        """The object key of a path relative to this location."""
        return f"{self.prefix}/{rel}" if self.prefix else rel

    def rel(self, key: str) -> str:
        return key[len(self.prefix) + 1:] if self.prefix else key

    def uri(self, rel: str) -> str:
        return f"s3://{self.bucket}/{self.key(rel)}"

    def __truediv__(self, rel: str | os.PathLike[str]) -> S3Location:
        return S3Location(self.bucket, self.key(str(rel).strip("/")))

    @property
    def name(self) -> str:
        return self.prefix.rpartition("/")[2]

    @property
    def stem(self) -> str:
        return Path(self.name).stem

    @property
    def suffix(self) -> str:
        return Path(self.name).suffix

    @property
    def parent(self) -> S3Location:
        return S3Location(self.bucket, self.prefix.rpartition("/")[0])

    def with_name(self, name: str) -> S3Location:
        return self.parent / name

    def resolve(self) -> S3Location:
        return self

    def relative_to(self, other: S3Location) -> Path:
        return Path(self.prefix.removeprefix(other.prefix).lstrip("/"))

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

    @property
    def client(self):
        """The boto3 S3 client of the current AWS environment."""
        who = tuple(os.environ.get(k) for k in ("AWS_ACCESS_KEY_ID", "AWS_PROFILE",
                                                "AWS_SHARED_CREDENTIALS_FILE"))
        return _client(self.endpoint, self.region, int(os.environ.get("PBD_S3_MAX_ATTEMPTS", "3")),
                       float(os.environ.get("PBD_S3_CONNECT_TIMEOUT_S", "5")), who)

    def _call(self, doing: str, method: str, **kwargs):
        from botocore import exceptions as bx

        try:
            return getattr(self.client, method)(Bucket=self.bucket, **kwargs)
        except (bx.BotoCoreError, bx.ClientError) as err:
            raise describe_failure(self, err, doing) from None

    def storage_options(self) -> dict[str, str]:
        """polars' `storage_options` for this location (same endpoint and credentials)."""
        import boto3

        creds = boto3.Session().get_credentials()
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

    # ------------------------------------------------------------------ path-like

    def is_file(self) -> bool:
        from botocore import exceptions as bx

        try:
            self.client.head_object(Bucket=self.bucket, Key=self.prefix)
            return True
        except bx.ClientError as err:
            if err.response.get("ResponseMetadata", {}).get("HTTPStatusCode") == 404:
                return False
            raise describe_failure(self, err, "read") from None
        except bx.BotoCoreError as err:
            raise describe_failure(self, err, "read") from None

    exists = is_file

    def is_dir(self) -> bool:
        """Whether any object lies under this prefix (an object store has no empty folders)."""
        got = self._call("list", "list_objects_v2", Prefix=self.key(""), MaxKeys=1)
        return bool(got.get("KeyCount", 0))

    def mkdir(self, *args, **kwargs) -> None:
        """Nothing to do: a prefix exists once an object is under it."""

    def read_bytes(self) -> bytes:
        return self._call("read", "get_object", Key=self.prefix)["Body"].read()

    def write_bytes(self, data: bytes) -> int:
        """One PUT: the object appears whole or not at all."""
        self._call("write to", "put_object", Key=self.prefix, Body=data)
        return len(data)

    def read_text(self, encoding: str = "utf-8") -> str:
        return self.read_bytes().decode(encoding)

    def write_text(self, text: str, encoding: str = "utf-8") -> int:
        return self.write_bytes(text.encode(encoding))

    def upload(self, local: str | os.PathLike[str]) -> None:
        """Upload a local file to this key (multipart for big files; whole or not at all)."""
        from botocore import exceptions as bx

        try:
            self.client.upload_file(str(local), self.bucket, self.prefix)
        except (bx.BotoCoreError, bx.ClientError) as err:
            raise describe_failure(self, err, "write to") from None
        except Exception as err:  # boto3's S3UploadFailedError wraps the ClientError
            cause = err.__context__ if isinstance(err.__context__, bx.ClientError) else err
            raise describe_failure(self, cause, "write to") from None

    def unlink(self, missing_ok: bool = False) -> None:
        self._call("delete from", "delete_object", Key=self.prefix)

    def stat(self) -> SimpleNamespace:
        head = self._call("read", "head_object", Key=self.prefix)
        return SimpleNamespace(st_size=int(head["ContentLength"]))

    def keys(self, suffix: str = "") -> list[S3Location]:
        """Every object under this prefix whose key ends with `suffix`, in key order."""
        from botocore import exceptions as bx

        out = []
        try:
            for page in self.client.get_paginator("list_objects_v2").paginate(
                    Bucket=self.bucket, Prefix=self.key("")):
                out += [S3Location(self.bucket, o["Key"]) for o in page.get("Contents", [])
                        if o["Key"].endswith(suffix)]
        except (bx.BotoCoreError, bx.ClientError) as err:
            raise describe_failure(self, err, "list") from None
        return out


def polars_source(path: Path | S3Location) -> tuple[str | Path, dict]:
    """(source, keyword arguments) for `pl.read_parquet` / `pl.scan_parquet` of `path`."""
    if isinstance(path, S3Location):
        return path.url, {"storage_options": path.storage_options()}
    return path, {}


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
