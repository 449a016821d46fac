"""The new-object loop: from an object nobody has seen to a registered pose model and a
live check, in stages that survive being stopped (``watchpose new-object``, issue 16).

* :mod:`~.state` — the run's state file: which stage is pending, running, done or
  skipped, how long each took (interrupted attempts counted to their last heartbeat),
  what each left behind; written atomically, so a ``kill -9`` at any moment leaves a
  state to resume;
* :mod:`~.goal` — the collection session's companion sink ``new-object-goal``: it ends
  the session once every shell reaches the coverage goal (or nothing reachable is left),
  and records the error of each kept sample's label where the camera knows the truth
  (the simulator);
* :mod:`~.report` — the report at the end: coverage per shell, images kept, label
  accuracy, the model's error on held-out views and on the live check, the time per
  stage, where on the balls the model is weak, the issue's goals met or missed.

The stages themselves are the existing commands (``calibrate-object``, ``collect``,
``postprocess``, ``train``, ``sim render``, ``eval``, ``localize``), called in-process by
:mod:`edge.cli.new_object`; nothing here repeats their logic.

May import the core, :mod:`edge.host`, :mod:`edge.markers`, :mod:`edge.dataset`,
:mod:`edge.collection` and :mod:`edge.localization`; never a plugin, never torch.
"""
