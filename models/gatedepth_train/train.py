"""Entry point: ``PYTHONPATH=models python -m gatedepth_train.train ...`` (also under torchrun)."""

from __future__ import annotations

import json
import sys

from .options import parse
from .trainer import Trainer


def main(argv: list[str] | None = None) -> int:
    opts = parse(argv)
    results = Trainer(opts).train()
    if results:
        print(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
