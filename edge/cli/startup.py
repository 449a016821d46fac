"""What the ``watchpose`` host does once when it starts, before any config is read.

The wings' config tables are registered here, explicitly, by name of their owners, the way
pytest's plugins add their ini keys when they are loaded: never as a side effect of an
import, so whether ``[collect]`` or ``[localize]`` validates does not depend on what was
imported first. :func:`edge.cli.app.main` calls :func:`register_config_sections` first;
an application (a test session, a benchmark) that loads configs without the command line
calls it itself.
"""

from __future__ import annotations

from edge.collection.processor import CollectConfig
from edge.host import config
from edge.localization.processor import LocalizeConfig

# owner module → its table (each class is marked with its table's name)
SECTIONS = (
    CollectConfig,  # [collect]: edge.collection.processor
    LocalizeConfig,  # [localize]: edge.localization.processor
)


def register_config_sections() -> None:
    """Add the wings' tables to the host's (``[session]``, ``[plugins]``); idempotent."""
    for cls in SECTIONS:
        config.add_section(cls)
