"""Imported once by the sweep's fork server: what every worker would otherwise load itself.

The local pool forks its workers from a ``forkserver`` preloaded with the sweep's modules
(:func:`benchmarks.sweep._local_context`).  Importing modules is not all a worker pays
for before its first task: the compiled controller step is loaded by numba at its first
call (about 0.2 s) and the nominal model's regressor is fitted at the first controller
built.  Doing both here, in the fork server, gives every forked worker them for free.
"""

from puma560.controllers.compiled import warm_up

warm_up()
