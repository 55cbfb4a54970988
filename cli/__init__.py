"""The ``gantrycal`` command line: argument handling and printing only.

The numerics and file formats are calib_core's, the service is backend's; ``cli`` imports
both and neither imports ``cli``. :func:`cli.main.main` runs the one parser tree;
``cli/errors.py`` is the one error handler (exit codes 0 / 1 / 2 / 3, ``--json`` error bodies).
"""
