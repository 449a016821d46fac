"""Built-in WatchPose plugins; each registers through the ``watchpose`` entry-point group."""
