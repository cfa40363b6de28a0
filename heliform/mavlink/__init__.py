"""The heliform MAVLink dialect: ``heliform.xml`` (common.xml plus the formation messages) and the
Python module generated from it by pymavlink's mavgen (``heliform_dialect``, checked in).

Regenerate after editing the XML with ``python -m heliform.mavlink.generate``; a test checks that
regenerating gives the checked-in file.
"""
