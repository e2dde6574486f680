"""The ``quadsitl`` command (``cli``: ``quadsitl run``, ``quadsitl fly``), on top of every other
package: it starts the simulator and autopilot processes (``launch``) and flies missions with the
ground-station tools (``fly``). Nothing below imports it."""
