from atloc.cli import main
from atloc.console import exit_process

if __name__ == "__main__":  # a spawned child (atloc.side_process) imports this module as __mp_main__
    exit_process(main())
