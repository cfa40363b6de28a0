"""Pure mathematics of the method: no sockets, no clocks, no globals, no configuration files.

The parameters come as plain records from ``heliform.controller`` (read from TOML by
``heliform.controller_config``).

One module per concept (theory section in brackets):

- ``sig``          power functions sig^gamma (1.5)
- ``graph``        communication graph, grounded Laplacian H (4)
- ``rbf``          radial-basis-function network (5.2)
- ``fmnndo``       finite-time multivariable NN disturbance observer (5)
- ``nftsm``        nonsingular fast terminal sliding surface and reaching law (6.1, 6.2)
- ``thrust``       commanded specific force -> (T_M, phi_d, theta_d) (3.2)
- ``levant``       finite-time sliding-mode differentiator for the attitude command (7)
- ``allocation``   affine torque map and its inverse (3.3)
- ``formation``    the distributed outer (position) loop (4.3, 6)
- ``attitude``     the NFTSM + FMNNDO inner (attitude) loop (8)
- ``pid``          the cascaded PID baseline (13.2)
- ``trajectory``   leader reference trajectories (built from ``heliform.trajectory_spec``)
- ``offsets``      formation slots, constant or reshaping over time
- ``vehicle``      one follower's multi-rate controller: the object heli-fcs and the in-process runner step
"""
