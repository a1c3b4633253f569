"""The ``dvsa`` console script: a verb on a running graph (:mod:`.shell`) starts without what the
other commands import (every controller, SciPy's signal tools, Dask, matplotlib: 2-5 s here per
call); everything else is :mod:`.cli`'s, which lists the verbs in its help too."""
from __future__ import annotations

import sys
from typing import Sequence

from . import shell


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if shell.is_verb(args):
        return shell.main(args)
    from .cli import main as full  # lazy on purpose: the imports a verb does without

    return full(args)


if __name__ == "__main__":
    raise SystemExit(main())
