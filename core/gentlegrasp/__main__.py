"""``python -m gentlegrasp ...`` (and ``torchrun ... -m gentlegrasp train ...``): the CLI."""

from gentlegrasp.cli import main

if __name__ == "__main__":
    main()
