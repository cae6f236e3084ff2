"""The Python entry point: run a protocol (an object or a YAML path) and get its results.

    >>> import vprbench
    >>> result = vprbench.run("protocols/quickstart.yaml", overrides=["localization.d=1.0"],
    ...                       results="/tmp/results")              # doctest: +SKIP
    >>> result.summary[["cell", "condition", "recall_at_1"]]       # doctest: +SKIP
    >>> result.queries.head(); result.out_dir                      # doctest: +SKIP

It is the same run as ``vprbench run``: the same results folder, ``run.log``, report and
folder rules (another protocol's folder is refused unless ``overwrite=True``). The
function lives in :mod:`vprbench.run`, beside the runner it calls.
"""

from vprbench.run import RunResult, run

__all__ = ["RunResult", "run"]
