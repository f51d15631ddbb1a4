"""Security of the web app: cookies and CSRF, the admin token, request size and rate limits, and
the response headers (Content-Security-Policy) of every answer.

- Worker session: `pbd_session` (256 random bits, HttpOnly, SameSite=Lax, Path=/) and `pbd_csrf`
  (readable by the page, derived from the session token); every POST under `/api/` carries
  `X-CSRF-Token` equal to it. Lax, not Strict: Prolific and plain links open the study link
  from another site, and a Strict cookie set on that redirect is not sent on the 303 to `/w/`;
  Lax still keeps it off cross-site POSTs, and the header is what the server checks. An MTurk
  HIT shows the page in an iframe on mturk.com, where only `SameSite=None; Secure` cookies are
  sent: MTurk sessions get those when the request came over HTTPS.
- Admin: a token created on first start, printed once, stored as its SHA-256 under
  `<data>/web/admin_token.sha256` (mode 0600; on an object store, that object). Admin requests carry it as
  `Authorization: Bearer <token>` or in the HttpOnly `pbd_admin` cookie set by `/admin/login`;
  admin form posts carry a CSRF field derived from it.
- Limits: request bodies above `max_body` bytes answer 413; a token bucket per session token
  (or per client address without one) answers 429.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import secrets
import threading
import time
from pathlib import Path
from typing import Final

__all__ = [
    "CSP",
    "MAX_BODY_BYTES",
    "RateLimiter",
    "SecurityMiddleware",
    "admin_csrf",
    "check_admin_token",
    "ensure_admin_token",
    "session_csrf",
]

MAX_BODY_BYTES: Final = 64 * 1024
CSP: Final = (
    "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; "
    "connect-src 'self'; worker-src 'self' blob:; object-src 'none'; base-uri 'none'; "
    "form-action 'self' https://www.mturk.com https://workersandbox.mturk.com; "
    "frame-ancestors 'self' https://www.mturk.com https://workersandbox.mturk.com"
)
_ADMIN_FILE: Final = "admin_token.sha256"


def session_csrf(token: str) -> str:
    """The CSRF value of a session: bound to its token, so it cannot be planted."""
    return hashlib.sha256(b"pbd-csrf:" + token.encode()).hexdigest()[:32]


def admin_csrf(token: str) -> str:
    return hashlib.sha256(b"pbd-admin-csrf:" + token.encode()).hexdigest()[:32]


def ensure_admin_token(data_dir) -> str | None:
    """Create the admin token if there is none; returns it (to print once), else None. On an
    object store (`S3Location`) the hash is an object, created by a conditional put: of several
    servers starting at once, one creates it (and prints the token), the others find it."""
    from pipelines.store.location import S3Location

    if isinstance(data_dir, S3Location):
        return _ensure_admin_object(data_dir / "web" / _ADMIN_FILE)
    d = Path(data_dir) / "web"
    d.mkdir(parents=True, exist_ok=True)
    f = d / _ADMIN_FILE
    if f.exists():
        return None
    token = secrets.token_urlsafe(32)
    fd = os.open(f, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as out:
        out.write(hashlib.sha256(token.encode()).hexdigest() + "\n")
    return token


def _ensure_admin_object(obj) -> str | None:
    from botocore import exceptions as bx

    from pipelines.store.location import describe_failure

    token = secrets.token_urlsafe(32)
    body = (hashlib.sha256(token.encode()).hexdigest() + "\n").encode()
    try:
        obj.client.put_object(Bucket=obj.bucket, Key=obj.prefix, Body=body, IfNoneMatch="*")
    except bx.ClientError as err:
        if err.response.get("ResponseMetadata", {}).get("HTTPStatusCode") in (409, 412):
            return None  # there is one (another server's, or an earlier start's)
        raise describe_failure(obj, err, "write to") from None
    except bx.BotoCoreError as err:
        raise describe_failure(obj, err, "write to") from None
    return token


def check_admin_token(data_dir, token: str | None) -> bool:
    from pipelines.store.location import ObjectStoreError, S3Location

    if not token or len(token) > 200:
        return False
    root = data_dir if isinstance(data_dir, S3Location) else Path(data_dir)
    try:
        want = (root / "web" / _ADMIN_FILE).read_text().strip()
    except (OSError, ObjectStoreError):
        return False
    return hmac.compare_digest(want, hashlib.sha256(token.encode()).hexdigest())


class RateLimiter:
    """Token buckets: `rate` requests per second sustained, bursts of `burst`, per key."""

    def __init__(self, rate: float, burst: int, max_keys: int = 100_000):
        self.rate, self.burst, self.max_keys = rate, burst, max_keys
        self._buckets: dict[str, tuple[float, float]] = {}
        self._lock = threading.Lock()

    def allow(self, key: str) -> bool:
        now = time.monotonic()
        with self._lock:
            tokens, last = self._buckets.get(key, (float(self.burst), now))
            tokens = min(float(self.burst), tokens + (now - last) * self.rate)
            ok = tokens >= 1.0
            self._buckets[key] = (tokens - 1.0 if ok else tokens, now)
            if len(self._buckets) > self.max_keys:
                self._buckets.pop(next(iter(self._buckets)))
            return ok


def _error(status: int, field: str, value, message: str) -> bytes:
    return json.dumps({"error": {"field": field, "value": value, "message": message}}).encode()


class SecurityMiddleware:
    """Pure ASGI: security headers on every answer, the body size limit and the rate limit."""

    def __init__(self, app, *, max_body: int = MAX_BODY_BYTES, limiter: RateLimiter | None = None):
        self.app = app
        self.max_body = max_body
        self.limiter = limiter

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = dict(scope.get("headers") or [])

        async def send_with_headers(message):
            if message["type"] == "http.response.start":
                h = list(message.get("headers") or [])
                h += [
                    (b"content-security-policy", CSP.encode()),
                    (b"x-content-type-options", b"nosniff"),
                    (b"referrer-policy", b"same-origin"),
                    (b"cross-origin-opener-policy", b"same-origin"),
                ]
                if not any(k == b"cache-control" for k, _ in h):
                    h.append((b"cache-control", b"no-store"))
                message = {**message, "headers": h}
            await send(message)

        async def reject(status: int, field: str, value, msg: str):
            await send_with_headers(
                {
                    "type": "http.response.start",
                    "status": status,
                    "headers": [(b"content-type", b"application/json")],
                }
            )
            await send({"type": "http.response.body", "body": _error(status, field, value, msg)})

        if self.limiter is not None:
            key = _session_cookie(headers.get(b"cookie", b"")) or (scope.get("client") or ("?",))[0]
            if not self.limiter.allow(key):
                await reject(429, "rate", self.limiter.rate, "too many requests: slow down")
                return
        length = headers.get(b"content-length")
        if length is not None:
            try:
                n = int(length)
            except ValueError:
                await reject(400, "content-length", length.decode("latin-1")[:40], "not a number")
                return
            if n > self.max_body:
                await reject(413, "body", n, f"request body larger than {self.max_body} bytes")
                return
        seen = 0
        too_big = False

        async def limited_receive():
            nonlocal seen, too_big
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.max_body:
                    too_big = True
                    return {"type": "http.disconnect"}
            return message

        await self.app(scope, limited_receive, send_with_headers)


def _session_cookie(raw: bytes) -> str | None:
    for part in raw.decode("latin-1").split(";"):
        k, _, v = part.strip().partition("=")
        if k == "pbd_session" and v:
            return "s:" + v[:100]
        if k == "pbd_admin" and v:
            return "a:" + v[:100]
    return None
