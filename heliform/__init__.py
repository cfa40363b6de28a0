"""Shared foundation of heliform: configuration loading, airframes and the optional JIT.

The three product packages stand on this one: ``sitl`` (the plant), ``fcs`` (the flight
controller) and ``gcs_tools`` (ground tools and launcher). ``sitl`` and ``fcs`` never import
each other; what both need (an airframe's parameters, how a TOML file is validated) lives here.
"""

__version__ = "0.1.0"
