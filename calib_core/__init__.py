"""gantrycal core: pure numerics for gantry hand-eye calibration (numpy + OpenCV, no web).

Frames (see docs/conventions.md): millimetres everywhere; ``tool = cam2tool · cam``;
``base = tool + tcp`` (a gantry never rotates its tool).
"""

__version__ = "0.1.0"
