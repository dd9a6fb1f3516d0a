"""Controllers for the SMA joint. They see only a plant's measured angle and write duties."""
from .pi import PIController, AntagonisticPI, PI_PRESETS
from .open_loop import OpenLoopPulse

__all__ = ["PIController", "AntagonisticPI", "PI_PRESETS", "OpenLoopPulse"]
