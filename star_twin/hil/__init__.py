"""Hardware-in-the-loop: wire protocols, host adapters and the bench emulator.

- link: COBS framing and CRC-16 (:mod:`~star_twin.hil.link`), the reliable endpoint
  (:mod:`~star_twin.hil.endpoint`), the two devices' messages (``bridge_protocol``,
  ``grabber_protocol``) and the LM629 (``lm629``), all pure; the wire format is ``hil/PROTOCOL.md``.
- host: ``host_link`` (ports, I/O threads, real-time scheduling), ``host_grabber``,
  ``host_bridge`` (the Serial* adapters of the flight ports). The HIL run itself is
  :mod:`star_twin.session.hil`; the subcommands are :mod:`star_twin.cli.hil`.
  ``preflight``: the pre-flight timing check (can this machine hold the period now?).
- emulator: ``emu_lm629``, ``emu_bridge``, ``emu_grabber`` (chip and firmwares),
  ``emu_pty`` (pty transport, fault injection), ``emu_render``, ``emu_ports`` (ports
  file, truth side channel), ``bench`` and ``emu_process`` (``star-twin bench``).

May import: star_twin.core, star_twin.twin (the emulator drives a twin through its
public plant API), serial, cobs, numpy; never session, analysis or cli.
"""
