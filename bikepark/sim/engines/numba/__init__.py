"""The ``numba`` engine: one compiled integrator (:mod:`.integrator`) bound to each closed
loop (:mod:`.models`), the numerical core compiled from its own source
(:mod:`.compiler`, :mod:`.cache`), driven per chunk by :mod:`.engine`. Importing this
package imports numba; nothing compiles until a kernel is first used."""
