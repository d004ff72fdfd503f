"""Files, plots and progress: everything pgax writes goes through an atomic rename."""

from pgax.io.files import save_figure, write_atomic, write_csv, write_json
from pgax.io.progress import run_in_chunks, run_vmapped

__all__ = ["run_in_chunks", "run_vmapped", "save_figure", "write_atomic", "write_csv", "write_json"]
