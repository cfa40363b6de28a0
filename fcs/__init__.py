"""heli-fcs: the per-vehicle flight controller.

``fcs.control`` holds the pure mathematics (observers, laws, filters, allocation) with no
sockets, clocks or globals; the rest of the package wires it to links and schedulers.
"""
