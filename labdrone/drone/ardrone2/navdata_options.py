"""The navdata options of the AR.Drone 2.0: one precompiled layout per tag, names and units.

Layouts follow ARDroneLib ``Soft/Common/navdata_common.h`` and ``navdata_keys.h`` (packed structs,
little-endian, ``bool_t`` = int32, ``matrix33_t`` = 9 f32, ``vector31_t`` = 3 f32, ``vector21_t`` =
2 f32, ``screen_point_t`` = 2 i32, 6 x 5 trackers, 4 detection results). The option sizes are
those ps-drone checks against real drones: demo 148, time 8, raw_measures 52, phys_measures 46,
gyros_offsets 16, euler_angles 12, references 88, trims 16, rc_references 24, pwm 92 (76 before
firmware 2.4.8), altitude 56, vision_raw 16, vision_of 44, vision 92, vision_perf 108,
trackers_send 364, vision_detect 328, watchdog 8, adc_data_frame 40, video_stream 65, games 12,
pressure_raw 18, magneto 83, wind_speed 64 (56 before), kalman_pressure 72, hdvideo_stream 32,
wifi 8, tag 27 zimmu_3000 12 (before 2.4.8) or gps 216 (after), checksum 8.

Every layout is one `struct.Struct` of the option's body (after its 4-byte header), so a parser
decodes an option with one ``unpack_from`` at the option's offset. The values come out flat, in
field order (an array field contributes ``count`` values). The firmware only ever extends an
option at its end (navdata_common.h): an option of another size is decoded for the fields that
fit (`decode_option`) and the rest is reported as extra bytes.

Units: ``unit`` is the wire unit where ARDroneLib or ps-drone state it, None where no source does
(such values are reported raw only). `si_value` converts a wire value to SI; angles and rates keep
the drone's own FRD signs (no frame change here: ``navdata.to_sample`` does that for the sample).
The demo altitude is taken as mm like the rest of LabDrone (navdata_common.h says cm; most
clients, and this project, read mm).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

__all__ = [
    "Field",
    "OptionLayout",
    "FieldValue",
    "LAYOUTS",
    "OPTION_NAMES",
    "FAST_STRUCTS",
    "FULL_MASK",
    "layout_for",
    "decode_option",
    "describe_option",
    "encode_option",
    "si_value",
]

GRAVITY_M_S2 = 9.80665
_TIME_US_BITS = 21


@dataclass(frozen=True)
class Field:
    """One field of an option: its name, struct code, element count and wire unit (or None)."""

    name: str
    code: str
    count: int = 1
    unit: str | None = None


@dataclass(frozen=True)
class OptionLayout:
    """The layout of one option's body.

    Attributes
    ----------
    tag, name : int, str
        Option tag and ARDroneLib name (without the ``navdata_`` prefix).
    fields : tuple of Field
        In wire order.
    struct : struct.Struct
        All fields, little-endian, packed.
    sizes : tuple of int
        Option sizes on the wire (header included) seen from real firmware; the first is the full
        layout, the others older, shorter versions of it.
    """

    tag: int
    name: str
    fields: tuple[Field, ...]
    struct: struct.Struct
    sizes: tuple[int, ...]

    @property
    def size(self) -> int:
        """Option size on the wire of the full layout (4-byte header included)."""
        return 4 + self.struct.size

    def prefix(self, body_bytes: int) -> tuple[struct.Struct, int]:
        """The longest field prefix fitting in ``body_bytes`` bytes: (its struct, its field count)."""
        fmt, used, n = "<", 0, 0
        for f in self.fields:
            step = struct.calcsize("<" + f.code) * f.count
            if used + step > body_bytes:
                break
            fmt += f"{f.count}{f.code}" if f.count > 1 else f.code
            used += step
            n += 1
        return struct.Struct(fmt), n


def _layout(tag: int, name: str, fields: list[Field], *, older: tuple[int, ...] = ()) -> OptionLayout:
    fmt = "<" + "".join(f"{f.count}{f.code}" if f.count > 1 else f.code for f in fields)
    st = struct.Struct(fmt)
    return OptionLayout(tag=tag, name=name, fields=tuple(fields), struct=st, sizes=(4 + st.size,) + older)


F = Field
_M33, _V31 = 9, 3

_TABLE = [
    _layout(0, "demo", [
        F("ctrl_state", "I"), F("battery", "I", unit="%"),
        F("theta", "f", unit="mdeg"), F("phi", "f", unit="mdeg"), F("psi", "f", unit="mdeg"),
        F("altitude", "i", unit="mm"),
        F("vx", "f", unit="mm/s"), F("vy", "f", unit="mm/s"), F("vz", "f", unit="mm/s"),
        F("num_frames", "I"),
        F("detection_camera_rot", "f", _M33), F("detection_camera_trans", "f", _V31),
        F("detection_tag_index", "I"), F("detection_camera_type", "I"),
        F("drone_camera_rot", "f", _M33), F("drone_camera_trans", "f", _V31)]),
    _layout(1, "time", [F("time", "I", unit="tsecdec")]),
    _layout(2, "raw_measures", [
        F("raw_accs", "H", 3), F("raw_gyros", "h", 3), F("raw_gyros_110", "h", 2),
        F("vbat_raw", "I", unit="mV"),
        F("us_debut_echo", "H"), F("us_fin_echo", "H"), F("us_association_echo", "H"),
        F("us_distance_echo", "H"), F("us_courbe_temps", "H"), F("us_courbe_valeur", "H"),
        F("us_courbe_ref", "H"), F("flag_echo_ini", "H"), F("nb_echo", "H"), F("sum_echo", "I"),
        F("alt_temp_raw", "i", unit="mm"), F("gradient", "h")]),
    _layout(3, "phys_measures", [
        F("accs_temp", "f"), F("gyro_temp", "H"), F("phys_accs", "f", 3, unit="mg"),
        F("phys_gyros", "f", 3, unit="deg/s"), F("alim3V3", "I"), F("vrefEpson", "I"), F("vrefIDG", "I")]),
    _layout(4, "gyros_offsets", [F("offset_g", "f", 3, unit="deg/s")]),
    _layout(5, "euler_angles", [F("theta_a", "f", unit="mdeg"), F("phi_a", "f", unit="mdeg")]),
    _layout(6, "references", [
        F("ref_theta", "i", unit="mdeg"), F("ref_phi", "i", unit="mdeg"), F("ref_theta_I", "i", unit="mdeg"),
        F("ref_phi_I", "i", unit="mdeg"), F("ref_pitch", "i", unit="mdeg"), F("ref_roll", "i", unit="mdeg"),
        F("ref_yaw", "i", unit="mdeg/s"), F("ref_psi", "i", unit="mdeg"),
        F("vx_ref", "f", unit="mm/s"), F("vy_ref", "f", unit="mm/s"),
        F("theta_mod", "f", unit="rad"), F("phi_mod", "f", unit="rad"),
        F("k_v_x", "f"), F("k_v_y", "f"), F("k_mode", "I"),
        F("ui_time", "f"), F("ui_theta", "f"), F("ui_phi", "f"), F("ui_psi", "f"),
        F("ui_psi_accuracy", "f"), F("ui_seq", "i")]),
    _layout(7, "trims", [F("angular_rates_trim_r", "f"), F("euler_angles_trim_theta", "f", unit="mdeg"),
                         F("euler_angles_trim_phi", "f", unit="mdeg")]),
    _layout(8, "rc_references", [F("rc_ref_pitch", "i"), F("rc_ref_roll", "i"), F("rc_ref_yaw", "i"),
                                 F("rc_ref_gaz", "i"), F("rc_ref_ag", "i")]),
    _layout(9, "pwm", [
        F("motor", "B", 4), F("sat_motor", "B", 4), F("gaz_feed_forward", "f"), F("gaz_altitude", "f"),
        F("altitude_integral", "f"), F("vz_ref", "f", unit="mm/s"), F("u_pitch", "i"), F("u_roll", "i"),
        F("u_yaw", "i"), F("yaw_u_I", "f"), F("u_pitch_planif", "i"), F("u_roll_planif", "i"),
        F("u_yaw_planif", "i"), F("u_gaz_planif", "f"), F("current_motor", "H", 4, unit="mA"),
        F("altitude_prop", "f"), F("altitude_der", "f"), F("motor_status", "I", 4)], older=(76,)),
    _layout(10, "altitude", [
        F("altitude_vision", "i", unit="mm"), F("altitude_vz", "f", unit="mm/s"), F("altitude_ref", "i", unit="mm"),
        F("altitude_raw", "i", unit="mm"), F("obs_accZ", "f", unit="m/s^2"), F("obs_alt", "f", unit="m"),
        F("obs_x", "f", 3), F("obs_state", "I"), F("est_vb", "f", 2), F("est_state", "I")]),
    _layout(11, "vision_raw", [F("vision_tx_raw", "f"), F("vision_ty_raw", "f"), F("vision_tz_raw", "f")]),
    _layout(12, "vision_of", [F("of_dx", "f", 5), F("of_dy", "f", 5)]),
    _layout(13, "vision", [
        F("vision_state", "I"), F("vision_misc", "i"), F("vision_phi_trim", "f"), F("vision_phi_ref_prop", "f"),
        F("vision_theta_trim", "f"), F("vision_theta_ref_prop", "f"), F("new_raw_picture", "i"),
        F("theta_capture", "f", unit="mdeg"), F("phi_capture", "f", unit="mdeg"), F("psi_capture", "f", unit="mdeg"),
        F("altitude_capture", "i", unit="mm"), F("time_capture", "I", unit="tsecdec"),
        F("body_v", "f", 3, unit="mm/s"), F("delta_phi", "f"), F("delta_theta", "f"), F("delta_psi", "f"),
        F("gold_defined", "I"), F("gold_reset", "I"), F("gold_x", "f"), F("gold_y", "f")]),
    _layout(14, "vision_perf", [
        F("time_szo", "f"), F("time_corners", "f"), F("time_compute", "f"), F("time_tracking", "f"),
        F("time_trans", "f"), F("time_update", "f"), F("time_custom", "f", 20)]),
    _layout(15, "trackers_send", [F("locked", "i", 30), F("point", "i", 60)]),
    _layout(16, "vision_detect", [
        F("nb_detected", "I"), F("type", "I", 4), F("xc", "I", 4), F("yc", "I", 4), F("width", "I", 4),
        F("height", "I", 4), F("dist", "I", 4), F("orientation_angle", "f", 4), F("rotation", "f", 4 * _M33),
        F("translation", "f", 4 * _V31), F("camera_source", "I", 4)]),
    _layout(17, "watchdog", [F("watchdog", "i")]),
    _layout(18, "adc_data_frame", [F("version", "I"), F("data_frame", "B", 32)]),
    _layout(19, "video_stream", [
        F("quant", "B"), F("frame_size", "I"), F("frame_number", "I"), F("atcmd_ref_seq", "I"),
        F("atcmd_mean_ref_gap", "I", unit="ms"), F("atcmd_var_ref_gap", "f"), F("atcmd_ref_quality", "I"),
        F("out_bitrate", "I"), F("desired_bitrate", "I"), F("data", "i", 5), F("tcp_queue_level", "I"),
        F("fifo_queue_level", "I")]),
    _layout(20, "games", [F("double_tap_counter", "I"), F("finish_line_counter", "I")]),
    _layout(21, "pressure_raw", [F("up", "i"), F("ut", "h"), F("temperature_meas", "i"), F("pression_meas", "i")]),
    _layout(22, "magneto", [
        F("mx", "h"), F("my", "h"), F("mz", "h"), F("magneto_raw", "f", 3, unit="mG"),
        F("magneto_rectified", "f", 3, unit="mG"), F("magneto_offset", "f", 3, unit="mG"),
        F("heading_unwrapped", "f"), F("heading_gyro_unwrapped", "f"), F("heading_fusion_unwrapped", "f"),
        F("magneto_calibration_ok", "b"), F("magneto_state", "I"), F("magneto_radius", "f"),
        F("error_mean", "f"), F("error_var", "f"), F("error_mean_background", "f"), F("error_var_background", "f")]),
    _layout(23, "wind_speed", [
        F("wind_speed", "f", unit="m/s"), F("wind_angle", "f", unit="rad"), F("wind_compensation_theta", "f"),
        F("wind_compensation_phi", "f"), F("state_x1_x6", "f", 6), F("magneto_debug", "f", 3),
        F("state_x7", "f"), F("state_x8", "f")], older=(56,)),
    _layout(24, "kalman_pressure", [
        F("offset_pressure", "f"), F("est_z", "f"), F("est_zdot", "f"), F("est_bias_PWM", "f"),
        F("est_biais_pression", "f"), F("offset_US", "f"), F("prediction_US", "f"), F("cov_alt", "f"),
        F("cov_PWM", "f"), F("cov_vitesse", "f"), F("bool_effet_sol", "i"), F("somme_inno", "f"),
        F("flag_rejet_US", "i"), F("u_multisinus", "f"), F("gaz_altitude", "f"), F("flag_multisinus", "i"),
        F("flag_multisinus_debut", "i")]),
    _layout(25, "hdvideo_stream", [
        F("hdvideo_state", "I"), F("storage_fifo_nb_packets", "I"), F("storage_fifo_size", "I"),
        F("usbkey_size_kB", "I"), F("usbkey_freespace_kB", "I"), F("frame_number", "I"),
        F("usbkey_remaining_time", "I", unit="s")]),
    _layout(26, "wifi", [F("link_quality", "I")]),
    _layout(27, "gps", [
        F("latitude", "d", unit="deg"), F("longitude", "d", unit="deg"), F("elevation", "d", unit="m"),
        F("hdop", "d"), F("data_available", "I"), F("zero_validated", "i"), F("wpt_validated", "i"),
        F("lat0", "d", unit="deg"), F("long0", "d", unit="deg"), F("lat_fused", "d", unit="deg"),
        F("long_fused", "d", unit="deg"), F("gps_state", "I"), F("x_traj", "f"), F("x_ref", "f"),
        F("y_traj", "f"), F("y_ref", "f"), F("theta_p", "f"), F("phi_p", "f"), F("theta_i", "f"),
        F("phi_i", "f"), F("theta_d", "f"), F("phi_d", "f"), F("vdop", "d"), F("pdop", "d"),
        F("speed", "f", unit="m/s"), F("last_frame_timestamp", "I"), F("degree", "f", unit="deg"),
        F("degree_magnetic", "f", unit="deg"), F("ehpe", "f"), F("ehve", "f"), F("c_n0", "f"),
        F("nbsat", "I"), F("channels", "B", 24), F("is_gps_plugged", "i"), F("ephemeris_status", "I"),
        F("vx_traj", "f"), F("vy_traj", "f"), F("firmware_status", "I")]),
    _layout(28, "camera_settings", [F("temperature", "h")]),
    _layout(29, "host", [
        F("host_flag", "i"), F("host_gaz", "f"), F("host_yaw", "f"), F("host_phi", "f"), F("host_theta", "f"),
        F("host_magneto_psi", "f"), F("host_magneto_psi_accuracy", "f")]),
]
# Tag 27 before firmware 2.4.8 (12 bytes): navdata_zimmu_3000_t.
_ZIMMU = _layout(27, "zimmu_3000", [F("vzimmu_lsb", "i"), F("vzfind", "f")])

LAYOUTS: Mapping[int, OptionLayout] = MappingProxyType({lay.tag: lay for lay in _TABLE})
OPTION_NAMES: Mapping[int, str] = MappingProxyType({**{lay.tag: lay.name for lay in _TABLE}, 0xFFFF: "checksum"})
FULL_MASK = (1 << 28) - 1  # tags 0..27: what ``general:navdata_options`` asks for everything the 2.0 sends


def _fast_structs() -> dict[int, tuple[struct.Struct, OptionLayout]]:
    out: dict[int, tuple[struct.Struct, OptionLayout]] = {}
    for lay in (*_TABLE, _ZIMMU):
        for size in lay.sizes:
            st = lay.struct if size == lay.size else lay.prefix(size - 4)[0]
            out[lay.tag | size << 16] = (st, lay)
    return out


# Keyed by the option header read as one little-endian u32 (tag | size << 16): the parser's exact-
# size fast path is one dict look-up and one unpack_from.
FAST_STRUCTS: Mapping[int, tuple[struct.Struct, OptionLayout]] = MappingProxyType(_fast_structs())


def layout_for(tag: int, size: int) -> OptionLayout | None:
    """The layout to decode option ``tag`` of wire size ``size`` with (None for an unknown tag)."""
    if tag == 27 and size < LAYOUTS[27].size:
        return _ZIMMU
    return LAYOUTS.get(tag)


def decode_option(tag: int, data: bytes | memoryview, offset: int, size: int) -> tuple | None:
    """The values of option ``tag`` (wire size ``size``) whose header is at ``offset`` of ``data``.

    The exact known sizes take one precompiled ``unpack_from``; any other size decodes the fields
    that fit (an older or newer firmware's option). None for an unknown tag.
    """
    hit = FAST_STRUCTS.get(tag | size << 16)
    if hit is not None:
        return hit[0].unpack_from(data, offset + 4)
    lay = layout_for(tag, size)
    if lay is None:
        return None
    if size - 4 >= lay.struct.size:
        return lay.struct.unpack_from(data, offset + 4)
    return lay.prefix(size - 4)[0].unpack_from(data, offset + 4)


def encode_option(tag: int, values: Mapping[str, object] | None = None) -> bytes:
    """Option ``tag`` with its full layout (header included): named values, the rest zero.

    An array field takes a sequence of ``count`` values. Raises KeyError for an unknown tag and
    ValueError for an unknown field name or a wrong array length.
    """
    lay = LAYOUTS[tag]
    values = dict(values or {})
    flat: list[object] = []
    for f in lay.fields:
        v = values.pop(f.name, None)
        if v is None:
            flat.extend([0.0 if f.code in "fd" else 0] * f.count)
        elif f.count > 1:
            seq = list(v)  # type: ignore[call-overload]
            if len(seq) != f.count:
                raise ValueError(f"encode_option {lay.name}.{f.name}: expected {f.count} values; got {len(seq)}")
            flat.extend(seq)
        else:
            flat.append(v)
    if values:
        raise ValueError(f"encode_option {lay.name}: unknown fields {sorted(values)}")
    return struct.pack("<HH", tag, lay.size) + lay.struct.pack(*flat)


# wire unit -> (SI unit, factor); "tsecdec" (the drone's time word) is converted by a function
_SI: Mapping[str, tuple[str, float]] = MappingProxyType({
    "mdeg": ("rad", math.pi / 180e3), "deg": ("rad", math.pi / 180.0),
    "mdeg/s": ("rad/s", math.pi / 180e3), "deg/s": ("rad/s", math.pi / 180.0),
    "mm": ("m", 1e-3), "mm/s": ("m/s", 1e-3), "m": ("m", 1.0), "m/s": ("m/s", 1.0), "rad": ("rad", 1.0),
    "m/s^2": ("m/s^2", 1.0), "mg": ("m/s^2", GRAVITY_M_S2 * 1e-3), "mG": ("T", 1e-7), "mV": ("V", 1e-3),
    "mA": ("A", 1e-3), "ms": ("s", 1e-3), "s": ("s", 1.0), "%": ("fraction", 1e-2),
})


def si_value(unit: str | None, raw: float) -> tuple[float | None, str | None]:
    """``raw`` in wire unit ``unit`` as (SI value, SI unit); (None, None) when the unit is unknown."""
    if unit == "tsecdec":
        r = int(raw)
        return (r >> _TIME_US_BITS) + (r & ((1 << _TIME_US_BITS) - 1)) * 1e-6, "s"
    conv = _SI.get(unit) if unit is not None else None
    if conv is None:
        return None, None
    return raw * conv[1], conv[0]


@dataclass(frozen=True)
class FieldValue:
    """A decoded field: raw value(s) in the wire unit and, where the unit is known, SI value(s)."""

    name: str
    raw: object
    unit: str | None
    si: object
    si_unit: str | None


def describe_option(tag: int, size: int, values: tuple) -> tuple[tuple[FieldValue, ...], int]:
    """Named fields of a decoded option and the count of its bytes beyond the known fields.

    ``values`` is what `decode_option` returned for this option (possibly a field prefix).
    """
    lay = layout_for(tag, size)
    if lay is None:
        return (), max(size - 4, 0)
    out: list[FieldValue] = []
    k, used = 0, 0
    for f in lay.fields:
        if k + f.count > len(values):
            break
        raw = values[k] if f.count == 1 else list(values[k:k + f.count])
        k += f.count
        used += struct.calcsize("<" + f.code) * f.count
        if f.count == 1:
            si, si_unit = si_value(f.unit, raw)  # type: ignore[arg-type]
        else:
            pairs = [si_value(f.unit, r) for r in raw]  # type: ignore[union-attr]
            si, si_unit = ([p[0] for p in pairs], pairs[0][1]) if pairs and pairs[0][1] else (None, None)
        out.append(FieldValue(f.name, raw, f.unit, si, si_unit))
    return tuple(out), max(size - 4 - used, 0)
