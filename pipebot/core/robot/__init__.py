"""The robot: its wheel geometry (what the robot knows of itself), its plant (paper Eqs. 1-3: body,
motors, traction, drag, gravity), its two-phase
controller (phase 1 LQR + wheel PIDs, phase 2 VVA + error check, stop), and running the two
together (the motion model and its compiled tick loop; a perfect-knowledge route runner).

May import: :mod:`pipebot.core.geometry`, :mod:`pipebot.core.sensing` (the sensor kernels the tick
loop reads), :mod:`pipebot.core._jit`, :mod:`pipebot.core.metrics`, :mod:`pipebot.core.outcomes`,
:mod:`pipebot.mission`, :mod:`pipebot.units`.
"""
