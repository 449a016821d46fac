"""Benchmarks (outside the default test run): each is ``python -m bench.NAME``.

Like the ``watchpose`` command, a benchmark is an application that loads configs: the
wings' config tables are registered once here, when the package is imported, before any
benchmark module runs (:func:`edge.cli.startup.register_config_sections`).
"""

from edge.cli.startup import register_config_sections

register_config_sections()
