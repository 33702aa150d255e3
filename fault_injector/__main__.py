"""``python -m fault_injector`` is the ``fault-injector`` command."""

from .cli import main

if __name__ == "__main__":
    main()
