"""Who the vehicle is: AUTOPILOT_VERSION (capabilities, version, git hash, hardware UID) and
PROTOCOL_VERSION.

* Version: the installed package's (`importlib.metadata`), as MAVLink's major.minor.patch.type
  (a `.devN`/no release tag is FIRMWARE_VERSION_TYPE_DEV, `aN`/`bN`/`rcN` ALPHA/BETA/RC, a plain
  release OFFICIAL).
* Git hash: of the source the vehicle runs (`autopilot.build.git_hash`: the checkout's HEAD, or
  what the build recorded in an installed wheel). Built from a source archive without `.git`, the
  hash is unknown and sent as zeros (MAVLink: "not known").
  It goes into `flight_custom_version` as PX4 puts it: the first 16 hex digits as a little-endian
  64-bit number, the lowest three bytes overwritten by the vendor version (0.0.0 here), so that
  MAVSDK's `info.get_version().flight_sw_git_hash` shows the hash's first hex digits (nine, in
  MAVSDK 4.1: its formatting drops the tenth).
* Hardware UID: `uid` (64 bits) and `uid2` (18 bytes), from SHA-256 of the system ID and a
  per-install seed kept with the parameters (`ParamStore.seed`, a comment line in the parameter
  file): two vehicles (another system ID, or another install) differ, a restart keeps it.
  Without a parameter file the seed is fixed (all zeros): the UID then depends on the system ID
  only, and is the same on every such install.
* PROTOCOL_VERSION: version 200, min 100, max 200; `spec_version_hash` is the first 8 bytes of
  SHA-256 of the dialect's message definitions (id, name and CRC extra of every message, in
  order): pymavlink ships no git hash of the XML it was generated from, and this changes exactly
  when the definitions do. `library_version_hash` is the same for pymavlink's version string.
"""

from __future__ import annotations

import functools
import hashlib
import re

from bridge.mavlink.dialect import mavlink as M
from autopilot.build import git_hash, git_head, package_version  # noqa: F401 -- git_head: the tests' reference

PACKAGE = "auvemu"

CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | M.MAV_PROTOCOL_CAPABILITY_FTP
    | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)
UID_SALT = b"auvemu hardware uid v1"


def firmware_version(version: str) -> int:
    """MAVLink's flight_sw_version: (major << 24) | (minor << 16) | (patch << 8) | FIRMWARE_VERSION_TYPE."""
    found = re.match(r"(\d+)(?:\.(\d+))?(?:\.(\d+))?(.*)$", version.strip())
    if not found:
        return M.FIRMWARE_VERSION_TYPE_DEV
    major, minor, patch = (min(255, int(x or 0)) for x in found.group(1, 2, 3))
    tail = found.group(4).lower()
    if "dev" in tail or "+" in tail:
        kind = M.FIRMWARE_VERSION_TYPE_DEV
    elif "rc" in tail:
        kind = M.FIRMWARE_VERSION_TYPE_RC
    elif "b" in tail:
        kind = M.FIRMWARE_VERSION_TYPE_BETA
    elif "a" in tail:
        kind = M.FIRMWARE_VERSION_TYPE_ALPHA
    else:
        kind = M.FIRMWARE_VERSION_TYPE_OFFICIAL
    return (major << 24) | (minor << 16) | (patch << 8) | kind


def custom_version(hash_hex: str | None) -> list[int]:
    """flight_custom_version as PX4 fills it: the hash's first 16 hex digits little-endian, the
    lowest three bytes the vendor version (0.0.0)."""
    if not hash_hex:
        return [0] * 8
    raw = list(int(hash_hex[:16], 16).to_bytes(8, "little"))
    return [0, 0, 0] + raw[3:]


def hash_prefix_shown(hash_hex: str) -> str:
    """What MAVSDK 4.1 shows of a hash sent by `custom_version` (flight_sw_git_hash): the 5 bytes
    it reads are 10 hex digits, of which its formatting keeps 9."""
    return hash_hex[:9]


def hardware_uid(sysid: int, seed: bytes) -> tuple[int, list[int]]:
    """(uid, uid2): 8 and 18 bytes of SHA-256(salt, seed, system ID); never all zeros."""
    digest = hashlib.sha256(UID_SALT + bytes(seed) + int(sysid).to_bytes(2, "little")).digest()
    uid = int.from_bytes(digest[:8], "little") or 1
    uid2 = list(digest[8:26])
    if not any(uid2):
        uid2[0] = 1
    return uid, uid2


class Identity:
    """One vehicle's identity: what AUTOPILOT_VERSION and PROTOCOL_VERSION carry."""

    def __init__(self, sysid: int, seed: bytes = bytes(16)) -> None:
        self.sysid = sysid
        self.version = package_version()
        self.git_hash = git_hash()
        self.uid, self.uid2 = hardware_uid(sysid, seed)

    def autopilot_version(self, c_cast: bool = False):
        """AUTOPILOT_VERSION; `c_cast`: for a channel answered in the C-cast parameter convention
        (bridge/mavlink/params.py), whose capability bit it then carries instead of byte-wise's."""
        caps = CAPABILITIES
        if c_cast:
            caps = caps & ~M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
        return M.MAVLink_autopilot_version_message(
            caps, firmware_version(self.version), 0, 0, 0, custom_version(self.git_hash), [0] * 8, [0] * 8,
            0, 0, self.uid, self.uid2)

    def protocol_version(self):
        return M.MAVLink_protocol_version_message(200, 100, 200, spec_hash(), library_hash())


@functools.lru_cache(maxsize=1)
def spec_hash() -> list[int]:
    """First 8 bytes of SHA-256 of the dialect's message set (id, name, CRC extra, in id order)."""
    text = ";".join(f"{i}:{c.msgname}:{c.crc_extra}" for i, c in sorted(M.mavlink_map.items()))
    return list(hashlib.sha256(text.encode()).digest()[:8])


@functools.lru_cache(maxsize=1)
def library_hash() -> list[int]:
    from importlib import metadata

    try:
        version = metadata.version("pymavlink")
    except metadata.PackageNotFoundError:
        version = "unknown"
    return list(hashlib.sha256(f"pymavlink {version}".encode()).digest()[:8])
