"""The firmware's side of the PC link (issue 18): the protocol of
:mod:`firmware.link.protocol`."""
