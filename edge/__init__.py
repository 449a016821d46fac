"""WatchPose Edge host: hook specifications, plugin host, frame loop, data types, geometry,
coverage, gates, the collection session and the CLI. It imports no concrete plugin."""

__version__ = "0.1.0"
