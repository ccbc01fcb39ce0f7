# ruff: noqa: RUF012  (pymavlink message classes keep their field tables in class-level lists)
"""MAVLink messages the vehicle sends that pymavlink 2.4's dialects lack (PROTOCOL_VERSION).

PROTOCOL_VERSION (id 300, common.xml; CRC extra 217, 22 bytes) answers
MAV_CMD_REQUEST_PROTOCOL_VERSION. The class follows pymavlink's generated ones and is
registered in the ardupilotmega dialect's ``mavlink_map`` on import, so pymavlink decodes
it too (clients in tests, tlog readers in the same process).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

MAVLINK_MSG_ID_PROTOCOL_VERSION = 300


class MAVLink_protocol_version_message(mavlink2.MAVLink_message):  # noqa: N801
    """Version and capability of the protocol version (MAVLink 2 = 200)."""

    id = MAVLINK_MSG_ID_PROTOCOL_VERSION
    msgname = "PROTOCOL_VERSION"
    fieldnames = ["version", "min_version", "max_version", "spec_version_hash", "library_version_hash"]
    ordered_fieldnames = [
        "version",
        "min_version",
        "max_version",
        "spec_version_hash",
        "library_version_hash",
    ]
    fieldtypes = ["uint16_t", "uint16_t", "uint16_t", "uint8_t", "uint8_t"]
    fielddisplays_by_name: dict[str, str] = {}
    fieldenums_by_name: dict[str, str] = {}
    fieldunits_by_name: dict[str, str] = {}
    native_format = bytearray(b"<HHHBB")
    orders = [0, 1, 2, 3, 4]
    lengths = [1, 1, 1, 8, 8]
    array_lengths = [0, 0, 0, 8, 8]
    crc_extra = 217
    unpacker = struct.Struct("<HHH8B8B")
    instance_field = None
    instance_offset = -1

    def __init__(
        self,
        version: int,
        min_version: int,
        max_version: int,
        spec_version_hash: Sequence[int],
        library_version_hash: Sequence[int],
    ) -> None:
        mavlink2.MAVLink_message.__init__(self, self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self._instance_field = self.instance_field
        self._instance_offset = self.instance_offset
        self.version = version
        self.min_version = min_version
        self.max_version = max_version
        self.spec_version_hash = spec_version_hash
        self.library_version_hash = library_version_hash

    def pack(self, mav: mavlink2.MAVLink, force_mavlink1: bool = False) -> bytes:
        payload = self.unpacker.pack(
            self.version,
            self.min_version,
            self.max_version,
            *self.spec_version_hash[:8],
            *self.library_version_hash[:8],
        )
        return bytes(self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1))


mavlink2.mavlink_map.setdefault(MAVLINK_MSG_ID_PROTOCOL_VERSION, MAVLink_protocol_version_message)
