"""Controllers for the SMA joint. They see only a plant's measured angle and write duties."""
from controllers.open_loop import OpenLoopPulse
from controllers.pi import PI_PRESETS, AntagonisticPI, PIController

__all__ = ["PIController", "AntagonisticPI", "PI_PRESETS", "OpenLoopPulse"]
