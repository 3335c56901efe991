from atloc.cli import main
from atloc.command import exit_process

if __name__ == "__main__":  # a spawned child (atloc.side_executor) imports this module as __mp_main__
    exit_process(main())
