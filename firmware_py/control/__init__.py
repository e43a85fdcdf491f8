"""Control: the position, depth and heading controller and the thruster allocation.

Each fast-loop tick: ``Controller.update`` turns the goal and the estimate into a body
wrench, ``allocate`` turns that into the four jets' thrust and nozzle angles (pass the
previous command back in), and ``setpoints`` into the CAN records for the ESC.
"""

from firmware_py.control.allocation import JetCommand, allocate, setpoints
from firmware_py.control.controller import Controller

__all__ = ["Controller", "JetCommand", "allocate", "setpoints"]
