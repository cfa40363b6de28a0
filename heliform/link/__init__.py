"""The MAVLink link layer both ends of the HIL link share (the world's :mod:`sitl.hil_link`, the
controller's :mod:`fcs.plant_link`).

- :mod:`heliform.link.frames`: split bytes into CRC-checked frames, build frames;
- :mod:`heliform.link.counters`: what a link received, sent and dropped;
- :mod:`heliform.link.endpoints`: where a link's bytes go (TCP listen, TCP connect, UDP, serial),
  one class per transport;
- :mod:`heliform.link.shared`: a connection that several participants ride on (corking, riders);
- :mod:`heliform.link.serial_port`: a serial line read and written like a non-blocking socket.
"""
