"""The one ending every anchor script shares (stdlib only: each runs in its own venv)."""

import json
import os


def finish(result: dict, path: str | None) -> None:
    """Stamp the end load average, print the result as JSON and write it to `path`."""
    result["loadavg_end"] = os.getloadavg()[0]  # the machine may be shared
    text = json.dumps(result, indent=2)
    print(text)
    if path:
        with open(path, "w") as handle:
            handle.write(text + "\n")
