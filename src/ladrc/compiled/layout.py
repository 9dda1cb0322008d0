"""Codes and array layouts shared by the compiled kernel and its Python side (no Numba here).

``drives`` (8, n): flexible (1.0/0.0), stiffness, damping, rotor inertia, viscous,
Coulomb, Stribeck friction, Stribeck velocity.

``ctrl`` (8, n): LADRC: L1, L2, L3, K_p, K_d, b0, g1 = h²b0/2, g2 = h b0;
PID: K_p, K_i, K_d, bound on the integral (``inf``: none), then zeros.

``limits`` (2, n): torque limit, rate limit (``inf``: none).
"""

#: Controller kinds.
LADRC_KIND, PID_KIND = 0, 1
#: Status codes returned by the kernel.
OK, DIVERGED = 0, 1
#: Position of ``steps`` among the kernel's arguments (``tests/test_compiled.py`` checks it).
STEPS_ARG = 24
#: Position of ``v0`` among the kernel's arguments.
V0_ARG = 22
