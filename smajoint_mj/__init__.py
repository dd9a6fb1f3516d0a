"""smajoint: a digital twin of the SMA-wire bionic joint of Zhu et al. (Biomimetics 2024, 9, 210).

Layered subpackages, bottom first (:mod:`smajoint_mj.layers`): the ground
(:mod:`smajoint_mj.core`: parameters, the SMA wire model, the sensor, the plant interface the
controllers see), the MuJoCo joint (:mod:`smajoint_mj.sim`), the paper's experiments
(:mod:`smajoint_mj.experiments`), the writers (:mod:`smajoint_mj.io`), the studies and the
gymnasium environments (:mod:`smajoint_mj.studies`, :mod:`smajoint_mj.envs`) and the
``smajoint`` command line (:mod:`smajoint_mj.cli`).
"""

__version__ = "0.1.0"
