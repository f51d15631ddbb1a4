"""The crowd task on the web (`pbd serve`): a Starlette app over the event log.

`create_app(data_dir)` builds it; `WebState` holds the read models folded from the log; the
HTTP contract with the browser code is `pbd/web/API.md`.
"""

from pbd.web.app import create_app
from pbd.web.state import WebState

__all__ = ["WebState", "create_app"]
