"""``python -m escortctl`` and the ``escortctl`` console script: :func:`main`."""

from __future__ import annotations


def main() -> None:
    """The command line (:func:`escortctl.cli.script`), with the process's garbage collector
    set before the command line's imports (:func:`escortctl.process.fewer_collections`)."""
    from escortctl import process

    process.fewer_collections()
    from escortctl.cli import script

    script()


if __name__ == "__main__":
    main()
