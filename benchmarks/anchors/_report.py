"""The one ending every anchor script shares (stdlib only: each runs in its own venv)."""

import json
import os


def cpu() -> str:
    """The CPU's model and its widest vector extension, from /proc/cpuinfo ("" elsewhere): the
    2-core VM this runs on has been Intel with AVX-512 on some days and AMD with AVX2 on others,
    and the ratios between libraries move with it."""
    try:
        with open("/proc/cpuinfo") as handle:
            text = handle.read()
    except OSError:
        return ""
    model = next((line.split(":", 1)[1].strip() for line in text.splitlines()
                  if line.startswith("model name")), "")
    flags = next((line.split(":", 1)[1].split() for line in text.splitlines()
                  if line.startswith("flags")), [])
    widest = next((f for f in ("avx512f", "avx2", "avx") if f in flags), "no AVX")
    return f"{model} ({widest})"


def finish(result: dict, path: str | None) -> None:
    """Stamp the end load average, print the result as JSON and write it to `path`."""
    result["loadavg_end"] = os.getloadavg()[0]  # the machine may be shared
    text = json.dumps(result, indent=2)
    print(text)
    if path:
        with open(path, "w") as handle:
            handle.write(text + "\n")


def stamp(script: str, arguments: list[str]) -> dict:
    """When, where and how a benchmark ran: the first fields of its results file."""
    import datetime
    import platform

    return {"date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "machine": f"{platform.machine()}, {os.cpu_count()} cores", "cpu": cpu(),
            "command": " ".join(["python", script, *arguments])}


def save(result: dict, path: str | None) -> None:
    """Write `result` as JSON to `path` (nothing when None) and say so."""
    if path:
        with open(path, "w") as handle:
            handle.write(json.dumps(result, indent=2) + "\n")
        print(f"wrote {path}")
