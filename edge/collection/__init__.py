"""The paper's collection method, per frame: the virtual balls (:mod:`~.balls`), the gates
cheapest first (:mod:`~.gates`: tracking, shell, λ, object in view, motion, blur ρ), the blur
metric (:mod:`~.blur`), the motion monitor fed by IMU samples (:mod:`~.motion`), the
navigation hint (:mod:`~.navigation`), the AR overlay (:mod:`~.overlay`), the object
calibration (:mod:`~.object_calibration`) and the processor that ties them into one
per-frame step (:mod:`~.processor`).

May import the core (:mod:`edge.types`, :mod:`edge.errors`, :mod:`edge.geometry`,
:mod:`edge.files`), the host's types and config tables, :mod:`edge.markers` and
:mod:`edge.dataset`.
"""
