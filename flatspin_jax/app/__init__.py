"""The jobs behind the command line: the design job (:mod:`.design_job`), figures
(:mod:`.plots`) and the studies (:mod:`.studies`). Built on :mod:`flatspin_jax.design` and
everything below it."""
