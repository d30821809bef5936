"""The ``ecpid`` command line: one module per command (argparse, printing, exit codes).

Library calls raise ConfigError naming scenario keys or keyword arguments; the CLI shows
an argument as its flag (``jobs`` as ``--jobs``). Modules import the library inside their
handlers, so that ``ecpid --help`` starts without loading MuJoCo.
"""
