"""``dvsa study``: robustness and sensitivity of the controllers over many runs (spec, sampling,
batched runs on Dask, chunk store and resume, summary, figures, report.md)."""
from .cli import add_parser, main, run

__all__ = ["add_parser", "main", "run"]
