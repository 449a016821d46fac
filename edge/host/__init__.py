"""The host: hook specifications (:mod:`~edge.host.hookspecs`), the plugin host
(:mod:`~edge.host.registry`), configuration (:mod:`~edge.host.config`), the frame loop
(:mod:`~edge.host.loop`) and what it reports (:mod:`~edge.host.session_info`).

It knows no concrete plugin and no other wing: it imports only the top-level core
(:mod:`edge.types`, :mod:`edge.rig`, :mod:`edge.errors`, :mod:`edge.geometry`,
:mod:`edge.files`) and
itself; other wings appear in its annotations only (``TYPE_CHECKING``). What the loop runs
per frame (tracking, collection) is handed to it by the caller.
"""
