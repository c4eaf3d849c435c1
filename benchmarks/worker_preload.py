"""Imported once by the sweep's fork server: what every worker would otherwise load itself.

The local pool forks its workers from a ``forkserver`` preloaded with the sweep's modules
(:func:`benchmarks.executor._local_context`).  Importing modules is not all a worker pays
for before its first task: the compiled controller step is loaded by numba at its first
call (about 0.2 s) and the nominal model's regressor is fitted at the first controller
built; the env's compiled step (envs.effects.effect_step and finish_step) is loaded at
its first reset and step.  Doing all of it here, in the fork server, gives every forked
worker them for free.
"""

import numpy as np

from puma560.controllers.afismc_do import AFISMCDO
from puma560.envs.puma560_env import warm_up as warm_up_env

# Loads controllers.compiled.family_step (from numba's cache, or compiles it) and fits the
# nominal regressor of the 3-joint arm, in this process.  The first call of the kernel in a
# process costs about 0.2 s (numba loads its machine code).
AFISMCDO(active_joints=3, control_dt=1e-3).predict(np.zeros(15))
warm_up_env()
