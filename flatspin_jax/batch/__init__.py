"""Large batches: the Taylor-series engine (:mod:`.taylor`), the chunked, resumable, sharded
sweep (:mod:`.sweep`) and the zone map of 001 Fig. 2 (:mod:`.zonemap`). Built on
:mod:`flatspin_jax.physics` and the motion rule of :mod:`flatspin_jax.recovery.classify`."""
