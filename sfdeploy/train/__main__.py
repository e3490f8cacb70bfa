"""``python -m sfdeploy.train ARGS`` is ``sfdeploy train ARGS``: the entry point torchrun starts on every rank
(``torchrun --nproc-per-node N -m sfdeploy.train --vehicle V -o OUT ...``, see :mod:`.distributed`).

A rank stops like an interrupted one-process run on SIGTERM (torchrun stopping its workers) and gets
SIGTERM when its launcher dies."""

import sys

from ..cli.main import main
from .distributed import die_with_parent, interrupt_on_sigterm

if __name__ == "__main__":
    die_with_parent()
    interrupt_on_sigterm()
    sys.exit(main(["train", *sys.argv[1:]]))
