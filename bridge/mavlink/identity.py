"""Who the vehicle is: AUTOPILOT_VERSION (capabilities, version, git hash, hardware UID) and
PROTOCOL_VERSION.

* Version: the installed package's (`importlib.metadata`), as MAVLink's major.minor.patch.type
  (a `.devN`/no release tag is FIRMWARE_VERSION_TYPE_DEV, `aN`/`bN`/`rcN` ALPHA/BETA/RC, a plain
  release OFFICIAL).
* Git hash: of the source the vehicle runs (`autopilot.build.git_hash`: the checkout's HEAD, or
  what the build recorded in an installed wheel). Built from a source archive without `.git`, the
  hash is unknown and sent as zeros (MAVLink: "not known").
  It goes into `flight_custom_version` as QGroundControl reads it of any autopilot but PX4 (and
  as ArduPilot sends it): its first 8 hex digits as ASCII characters (InitialConnectStateMachine:
  "APM Firmware stores the first 8 characters of the git hash as an ASCII character string";
  PX4's binary layout, which the vehicle sent before, showed QGC an empty hash). common.xml
  describes the field as the hash's first 8 bytes, and MAVSDK reads PX4's layout whatever the
  autopilot (info_impl.cpp: bytes 3..7 reversed, in hex), so MAVSDK's `flight_sw_git_hash` shows
  the hex of those characters (`mavsdk_git_hash_shown`); the clients disagree, and QGC's reading
  for the vehicle's own identity (GENERIC) is the one followed.
* Hardware UID: `uid` (64 bits) and `uid2` (18 bytes), from SHA-256 of the system ID and a
  per-install seed kept with the parameters (`ParamStore.seed`, a comment line in the parameter
  file): two vehicles (another system ID, or another install) differ, a restart keeps it.
  Without a parameter file the seed is fixed (all zeros): the UID then depends on the system ID
  only, and is the same on every such install.
* PROTOCOL_VERSION: version 200, min 100, max 200, and common.xml's two hashes, "the first 8
  bytes (not characters printed in hex!) of the git hash": `library_version_hash` of the code
  that speaks MAVLink here (this package's commit, as for `flight_custom_version`; zeros when it
  is unknown), `spec_version_hash` of the MAVLink definitions, which pymavlink does not record
  (its generated dialect names the XML files, not their commit): zeros, "not known", as PX4
  sends it.
"""

from __future__ import annotations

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
    """flight_custom_version: the hash's first 8 hex digits as ASCII (QGroundControl's reading of
    a non-PX4 autopilot); zeros when the hash is unknown."""
    if not hash_hex:
        return [0] * 8
    return list(hash_hex[:8].encode("ascii"))


def mavsdk_git_hash_shown(custom: list[int]) -> str:
    """What MAVSDK 4.1's `info.get_version().flight_sw_git_hash` makes of `custom`
    (InfoImpl::swap_and_translate_binary_to_str of bytes 3..7: reversed, two hex digits each, the
    last digit cut by its snprintf bound)."""
    return "".join(f"{b:02x}" for b in reversed(custom[3:8]))[:9]


def hash_bytes(hash_hex: str | None) -> list[int]:
    """The first 8 bytes of a git hash (16 hex digits), as PROTOCOL_VERSION carries it; zeros if unknown."""
    return list(bytes.fromhex(hash_hex[:16])) if hash_hex else [0] * 8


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
            caps &= ~M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
            caps |= M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
        return M.MAVLink_autopilot_version_message(
            caps, firmware_version(self.version), 0, 0, 0, custom_version(self.git_hash), [0] * 8, [0] * 8,
            0, 0, self.uid, self.uid2)

    def protocol_version(self):
        return M.MAVLink_protocol_version_message(200, 100, 200, [0] * 8, hash_bytes(self.git_hash))
