"""MAVLink FTP (FILE_TRANSFER_PROTOCOL): there is no file system, so every request is refused at once.

Ground stations (MAVProxy, QGroundControl, MAVSDK) try to fetch parameters by FTP first
(``@PARAM/param.pck``) and fall back to the PARAM protocol when that fails. Answering each
request with a NAK right away (FileNotFound for opens and listings, UnknownCommand otherwise;
an ACK for session resets) makes the fallback immediate instead of a multi-second timeout.
"""
from __future__ import annotations

import struct

from .link_service import LinkService

OP_TERMINATE_SESSION, OP_RESET_SESSIONS, OP_LIST_DIRECTORY, OP_OPEN_FILE_RO = 1, 2, 3, 4
OP_ACK, OP_NAK = 128, 129
ERR_UNKNOWN_COMMAND, ERR_FILE_NOT_FOUND = 7, 10
_HDR = struct.Struct("<HBBBBBBI")     # seq, session, opcode, size, req_opcode, burst_complete, padding, offset


class FtpService(LinkService):
    def register(self, reg) -> None:
        reg.on_message("FILE_TRANSFER_PROTOCOL", self.on_ftp)

    def on_ftp(self, msg) -> None:
        payload = bytes(msg.payload)
        if len(payload) < _HDR.size:
            return
        seq, session, opcode, _size, _req, _burst, _pad, offset = _HDR.unpack_from(payload)
        if opcode in (OP_TERMINATE_SESSION, OP_RESET_SESSIONS):
            reply, data = OP_ACK, b""
        else:
            err = ERR_FILE_NOT_FOUND if opcode in (OP_LIST_DIRECTORY, OP_OPEN_FILE_RO) else ERR_UNKNOWN_COMMAND
            reply, data = OP_NAK, bytes([err])
        out = _HDR.pack((seq + 1) & 0xFFFF, session, reply, len(data), opcode, 0, 0, offset) + data
        self.host.mav.file_transfer_protocol_send(0, msg.get_srcSystem(), msg.get_srcComponent(),
                                                  list(out.ljust(251, b"\x00")))
