"""A loopback S3-compatible server for tests and `pbd bench store-s3`: moto's S3 in werkzeug.

Started by the test (or benchmark) itself on 127.0.0.1 and a free port; nothing else is needed.
Two things differ from `moto.server.ThreadedMotoServer`:

- moto 5.2's `put_object` checks `If-None-Match: *` and then stores the object in two separate
  steps (`moto/s3/responses.py`), with nothing holding a lock between them in its threaded
  server. No double win showed in 150 races of 6 threads here, but nothing guarantees it; real
  S3 decides a conditional put atomically and the commit protocol of `pipelines.store.objectlog`
  relies on that, so this server serializes every request that carries a condition header.
- Sockets get TCP_NODELAY: werkzeug writes the headers and the body in separate sends, which
  with Nagle's algorithm and delayed ACKs costs ~40 ms per request.
"""

from __future__ import annotations

import socket
import threading
from typing import Any

from werkzeug.serving import BaseWSGIServer, make_server

__all__ = ["LocalS3"]

_CONDITIONS = ("HTTP_IF_NONE_MATCH", "HTTP_IF_MATCH")


class LocalS3:
    """moto's S3 on the loopback interface, in a daemon thread of this process.

    Example:
        >>> with LocalS3() as s3:                                 # doctest: +SKIP
        ...     s3.create_bucket("study")
        ...     s3.environ()   # AWS_ENDPOINT_URL, credentials, region for a child process
    """

    ACCESS_KEY = "testing"  # moto accepts any credentials unless IAM checks are turned on
    SECRET_KEY = "testing"
    REGION = "us-east-1"

    def __init__(self, *, atomic_conditional: bool = True):
        self._atomic = atomic_conditional
        self._server: BaseWSGIServer | None = None
        self._thread: threading.Thread | None = None

    def start(self) -> LocalS3:
        from moto.moto_server.werkzeug_app import (
            DomainDispatcherApplication,
            MotoRequestHandler,
            create_backend_app,
        )

        moto_app = DomainDispatcherApplication(create_backend_app)
        gate = threading.Lock()
        atomic = self._atomic

        def app(environ: dict[str, Any], start_response):
            if atomic and any(k in environ for k in _CONDITIONS):
                with gate:
                    # the whole response is produced under the lock (moto answers in one piece)
                    return list(moto_app(environ, start_response))
            return moto_app(environ, start_response)

        class Handler(MotoRequestHandler):
            def setup(self) -> None:
                super().setup()
                self.connection.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

            def log_request(self, *args, **kwargs) -> None:  # quiet
                pass

        self._server = make_server("127.0.0.1", 0, app, threaded=True, request_handler=Handler)
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True,
                                        name="local-s3")
        self._thread.start()
        return self

    @property
    def endpoint(self) -> str:
        if self._server is None:
            raise RuntimeError("LocalS3: call start() first")
        host, port = self._server.server_address[:2]
        return f"http://{host}:{port}"

    def environ(self) -> dict[str, str]:
        """The standard AWS variables that point a client (or child process) at this server."""
        return {
            "AWS_ENDPOINT_URL": self.endpoint,
            "AWS_ACCESS_KEY_ID": self.ACCESS_KEY,
            "AWS_SECRET_ACCESS_KEY": self.SECRET_KEY,
            "AWS_DEFAULT_REGION": self.REGION,
            "AWS_EC2_METADATA_DISABLED": "true",
        }

    def client(self):
        """A boto3 S3 client of this server (for setting up buckets and policies)."""
        import boto3

        return boto3.client("s3", endpoint_url=self.endpoint, aws_access_key_id=self.ACCESS_KEY,
                            aws_secret_access_key=self.SECRET_KEY, region_name=self.REGION)

    def create_bucket(self, name: str) -> None:
        self.client().create_bucket(Bucket=name)

    def stop(self) -> None:
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
            self._server = None
        if self._thread is not None:
            self._thread.join(timeout=10)
            self._thread = None

    def __enter__(self) -> LocalS3:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
