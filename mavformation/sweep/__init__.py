"""Monte Carlo sweeps: the Cartesian product of missions, maps, seeds and `fly` / `plan` settings, run
as independent cases on Dask (a local cluster or an existing one), results in one parquet file.

spec.py (the TOML spec) -> cases.py (the product, stable ids) -> execute.py (Dask) running run_case.py
per case -> results.py (results.parquet, resumable) -> summary.py (summary.md) and figures.py (report).
"""

from __future__ import annotations

import importlib.util

from mavformation.errors import MavformationError


def require_distributed() -> None:
    """One line, not a traceback, when the `distributed` extra (Dask, pyarrow) is not installed."""
    missing = [name for name in ("distributed", "pyarrow") if importlib.util.find_spec(name) is None]
    if missing:
        raise MavformationError(f"sweep: {' and '.join(missing)} not installed; "
                                "pip install 'mavformation[distributed]'")
