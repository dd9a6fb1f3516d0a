"""smajoint: a digital twin of the SMA-wire bionic joint of Zhu et al. (Biomimetics 2024, 9, 210).

The MuJoCo model with the SMA wire model on its tendons (:mod:`.joint`), the plant interface
the controllers see (:mod:`.plant`), the paper's experiments (:mod:`.experiments`) and the
``smajoint`` command line (:mod:`.cli`).
"""

__version__ = "0.1.0"
