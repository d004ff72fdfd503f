"""Files, plots and progress: everything pgax writes goes through an atomic rename."""

from pgax.io.files import save_figure, write_atomic, write_csv, write_json

__all__ = ["run_in_chunks", "run_vmapped", "save_figure", "write_atomic", "write_csv", "write_json"]


def __getattr__(name: str):
    # The progress helpers import JAX; `pgax --help` and the file helpers need not.
    if name in ("run_in_chunks", "run_vmapped"):
        from pgax.io import progress

        return getattr(progress, name)
    raise AttributeError(f"module 'pgax.io' has no attribute {name!r}")
