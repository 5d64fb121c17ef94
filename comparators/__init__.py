"""Comparator controllers, each behind the batched Controller protocol of ``avo_verify``.

Each lives in its own module and imports its solver lazily, so importing one never pays for
another (``orca`` needs ``pyrvo``, ``mpc`` CasADi, ``cbf`` cvxpy).
"""
