"""`python -m mapgpt_cli ...`: the same as the `mapgpt` console script."""

from mapgpt_cli.cli.launcher import main

if __name__ == "__main__":
    main()
