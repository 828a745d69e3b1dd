"""One recovery trajectory and what happens on it: the diffrax solve, the events located
inside the solver steps, the motion class, the smooth margins, the attitude, and the batch
evaluator the searches share. Built on :mod:`flatspin_jax.physics`.

The submodules are imported on demand: :mod:`.classify` (the motion rule) must stay
importable without diffrax, for the batch engine."""
