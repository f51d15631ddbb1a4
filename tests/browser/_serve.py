"""The real app under uvicorn for the browser tests: `python _serve.py DATA_DIR PORT`.

Run as a child process so the server's threads live outside pytest's warning filters and the
fixture can stop it with a signal; candidate pools are small (`per_level`) to publish quickly.
"""

from __future__ import annotations

import sys
from pathlib import Path

import uvicorn

from pbd.web.app import create_app

PER_LEVEL = 4  # candidate query scenarios per difficulty level: small, the test needs few


def main() -> None:
    data_dir, port = Path(sys.argv[1]), int(sys.argv[2])
    app = create_app(data_dir, per_level=PER_LEVEL)
    uvicorn.run(app, host="127.0.0.1", port=port, log_level="warning", access_log=False)


if __name__ == "__main__":
    main()
