"""MicroPython firmware of the wpimu link (``wpimu_fw.py`` + the board's ``main.py``).

Copy ``wpimu_fw.mpy`` (``mpy-cross wpimu_fw.py``) and ``main.py`` to the board; this file
is not needed there. The host loads ``wpimu_fw.py`` only to run it under CPython against
the register model (:mod:`firmware_bridge.emulators`).
"""

from pathlib import Path

FIRMWARE_DIR = Path(__file__).resolve().parent
SOURCES = ("wpimu_fw.py", "main.py")
