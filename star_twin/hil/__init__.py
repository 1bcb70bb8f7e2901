"""Hardware-in-the-loop: wire protocols, host adapters and the bench emulator.

Split by role (``hil/PROTOCOL.md`` is the wire format for lab engineers):

- link: :mod:`~star_twin.hil.link` (COBS framing, CRC-16/CCITT-FALSE, the streaming
  decoder and the reliable endpoint; no I/O, clocks passed in).
- protocol: :mod:`~star_twin.hil.bridge_protocol` and
  :mod:`~star_twin.hil.grabber_protocol` (the two devices' messages),
  :mod:`~star_twin.hil.lm629` (LM629 command words, scaling, host driver); pure.
- host: :mod:`~star_twin.hil.host_link` (ports, I/O threads, real-time scheduling),
  :mod:`~star_twin.hil.host_grabber`, :mod:`~star_twin.hil.host_bridge` (the Serial*
  adapters of the flight ports), :mod:`~star_twin.session.hil` (``star-twin hil``).
- emulator: :mod:`~star_twin.hil.emu_lm629` (chip and motor),
  :mod:`~star_twin.hil.emu_bridge` and :mod:`~star_twin.hil.emu_grabber` (the two
  firmwares), :mod:`~star_twin.hil.emu_pty` (the pty transport and fault injection),
  :mod:`~star_twin.hil.emu_render`, :mod:`~star_twin.hil.emu_ports` (ports file, truth
  side channel), :mod:`~star_twin.hil.bench` and :mod:`~star_twin.hil.emu_process`
  (``star-twin bench``, and the bench in a process of its own).
- :mod:`~star_twin.cli.hil`: the ``bench`` and ``hil`` subcommands.
"""
