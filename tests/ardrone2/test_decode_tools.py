"""``labdrone navdata`` and ``labdrone video`` on the emulator's own traffic: captured on loopback
by client sockets, written as raw files and as pcap/pcapng (Ethernet/IPv4/UDP/TCP headers
synthesised around the captured payloads with dpkt), decoded back to what the emulator sent."""

import argparse
import json
import os
import select
import socket
import struct
import time
from dataclasses import replace
from pathlib import Path

import cv2
import dpkt
import numpy as np
import pytest

from labdrone.drone.ardrone2 import ArDroneEmulator, EmulatorPorts, navdata, navdata_options, video
from labdrone.executive import navdata_command, video_command
from labdrone.lab import default_lab_path, load_lab

pytestmark = pytest.mark.network

DRONE, CLIENT = "192.168.1.1", "192.168.1.2"
CLIENT_VIDEO_PORT = 50123
ISN = (1 << 32) - 20_000  # the drone's initial sequence number: the stream wraps past 2^32
MSS = 1448


@pytest.fixture(scope="module")
def captured():
    """~1.5 s of the emulator's full navdata (every option asked for) and video, as client
    sockets received them: (datagrams [(t, bytes)], video chunks [(t, bytes)], truth)."""
    base = load_lab(default_lab_path())
    sim = replace(base.sim, navdata=replace(base.sim.navdata, loss=0.0, jitter_s=0.0),
                  video=replace(base.sim.video, drop_probability=0.0, corrupt_probability=0.0, jitter_s=0.0))
    lab = replace(base, sim=sim)
    with ArDroneEmulator(lab, ports=EmulatorPorts("127.0.0.1", 0, 0, 0), seed=21, gop=10) as emu:
        p = emu.ports
        nav = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        nav.bind(("127.0.0.1", 0))
        at = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        vid = socket.create_connection(("127.0.0.1", p.video), timeout=2.0)
        try:
            nav.sendto(navdata.NAVDATA_TRIGGER, ("127.0.0.1", p.navdata))
            at.sendto(b'AT*CONFIG=1,"general:navdata_demo","FALSE"\r'
                      + f'AT*CONFIG=2,"general:navdata_options","{navdata_options.FULL_MASK}"\r'.encode(),
                      ("127.0.0.1", p.at))
            datagrams, chunks = [], []
            t0 = time.monotonic()
            end = t0 + 1.5
            while time.monotonic() < end:
                ready, _, _ = select.select([nav, vid], [], [], 0.05)
                for s in ready:
                    t = time.monotonic() - t0
                    if s is nav:
                        datagrams.append((t, nav.recvfrom(65536)[0]))
                    else:
                        chunks.append((t, vid.recv(65536)))
        finally:
            for s in (nav, at, vid):
                s.close()
        truth = dict(emu.recorded_samples())
        frames = video.PaveStreamParser().feed(b"".join(c for _, c in chunks))
        images = {f.header.frame_number: emu.recorded_image(f.header.frame_number) for f in frames}
    full = [d for _, d in datagrams if len(navdata.parse_packet(d).tags) == 29]
    assert len(full) > 100 and len(frames) >= 10  # 200 Hz navdata, ~30 Hz video on a loaded runner
    return datagrams, chunks, truth, images


def _eth(ip):
    return dpkt.ethernet.Ethernet(src=b"\x90\x03\xb7\x00\x00\x01", dst=b"\x02\x00\x00\x00\x00\x02",
                                  type=dpkt.ethernet.ETH_TYPE_IP, data=ip)


def _ip(src, dst, proto, payload, *, ident=0, offset=0, mf=False):
    ip = dpkt.ip.IP(src=socket.inet_aton(src), dst=socket.inet_aton(dst), p=proto, id=ident, ttl=64, data=payload)
    ip.offset, ip.mf = offset, int(mf)
    ip.len = 20 + len(payload)
    return ip


def _udp_ip_packets(src, dst, sport, dport, payload, ident, mtu=1500):
    """IPv4 packets (fragmented at ``mtu``, as the drone's Wi-Fi does) carrying one UDP datagram."""
    udp = struct.pack("!HHHH", sport, dport, 8 + len(payload), 0) + payload
    step = (mtu - 20) // 8 * 8
    return [_ip(src, dst, dpkt.ip.IP_PROTO_UDP, udp[k:k + step], ident=ident, offset=k, mf=k + step < len(udp))
            for k in range(0, len(udp), step)]


def _tcp(src, dst, sport, dport, seq, flags, data=b"", ack=0):
    tcp = dpkt.tcp.TCP(sport=sport, dport=dport, seq=seq % (1 << 32), ack=ack, flags=flags, win=65535, data=data)
    return _ip(src, dst, dpkt.ip.IP_PROTO_TCP, bytes(tcp))


def _timeline(datagrams, chunks, *, drop_segment=None):
    """(t, IP packet) of the capture: the start request, every navdata datagram, the video
    connection with the stream cut in MSS segments, every 7th sent twice (a retransmission),
    segments 3 and 4 swapped (out of order), segment ``drop_segment`` missing (a hole); and the
    number of bytes missing."""
    out = [(0.0, _udp_ip_packets(CLIENT, DRONE, 5554, 5554, navdata.NAVDATA_TRIGGER, 1)[0]),
           (0.0, _tcp(CLIENT, DRONE, CLIENT_VIDEO_PORT, 5555, 1000, dpkt.tcp.TH_SYN)),
           (0.0, _tcp(DRONE, CLIENT, 5555, CLIENT_VIDEO_PORT, ISN, dpkt.tcp.TH_SYN | dpkt.tcp.TH_ACK, ack=1001))]
    for k, (t, d) in enumerate(datagrams):
        out += [(t, ip) for ip in _udp_ip_packets(DRONE, CLIENT, 5554, 5554, d, 100 + k)]
    segments, seq = [], ISN + 1
    for t, chunk in chunks:
        for k in range(0, len(chunk), MSS):
            part = chunk[k:k + MSS]
            segments.append((t, _tcp(DRONE, CLIENT, 5555, CLIENT_VIDEO_PORT, seq, dpkt.tcp.TH_ACK | dpkt.tcp.TH_PUSH,
                                     part, ack=1001)))
            seq += len(part)
    segments[3], segments[4] = segments[4], segments[3]
    timeline, hole_bytes = [], 0
    for k, seg in enumerate(segments):
        if k == drop_segment:
            hole_bytes = len(dpkt.tcp.TCP(bytes(seg[1].data)).data)
            continue
        timeline.append(seg)
        if k % 7 == 6:
            timeline.append(seg)
            timeline.append((seg[0], _tcp(CLIENT, DRONE, CLIENT_VIDEO_PORT, 5555, 1001, dpkt.tcp.TH_ACK)))
    return sorted(out + timeline, key=lambda p: p[0]), hole_bytes


def _write_pcap(path, timeline, *, linktype=dpkt.pcap.DLT_EN10MB, ng=False):
    with open(path, "wb") as fh:
        w = dpkt.pcapng.Writer(fh, linktype=linktype) if ng else dpkt.pcap.Writer(fh, linktype=linktype)
        for t, ip in timeline:
            frame = bytes(_eth(ip)) if linktype == dpkt.pcap.DLT_EN10MB else bytes(ip)
            if linktype == dpkt.pcap.DLT_LINUX_SLL:
                frame = struct.pack("!HHH8sH", 0, 1, 6, b"\x90\x03\xb7\x00\x00\x01\x00\x00", 0x0800) + bytes(ip)
            w.writepkt(frame, ts=1_700_000_000.0 + t)
    return str(path)


@pytest.fixture(scope="module")
def files(captured, tmp_path_factory):
    datagrams, chunks, _, _ = captured
    d = tmp_path_factory.mktemp("captures")
    nav_dir = d / "navdata"
    nav_dir.mkdir()
    for k, (_, data) in enumerate(datagrams, start=1):
        (nav_dir / f"p{k}.bin").write_bytes(data)  # p2 before p10: natural order
    one = next(data for _, data in datagrams if len(data) > 2000)
    (d / "one.bin").write_bytes(one)
    (d / "video.raw").write_bytes(b"".join(c for _, c in chunks))
    timeline, _ = _timeline(datagrams, chunks)
    hole, hole_bytes = _timeline(datagrams, chunks, drop_segment=20)
    return {"dir": str(nav_dir), "one": str(d / "one.bin"), "raw_video": str(d / "video.raw"),
            "pcap": _write_pcap(d / "c.pcap", timeline), "pcapng": _write_pcap(d / "c.pcapng", timeline, ng=True),
            "hole": _write_pcap(d / "hole.pcap", hole), "hole_bytes": hole_bytes, "tmp": d}


def tool(module, argv, capsys):
    parser = argparse.ArgumentParser()
    module.add_arguments(parser)
    code = module.run(parser.parse_args(argv))
    out, err = capsys.readouterr()
    return code, out, err


def json_lines(module, argv, capsys):
    code, out, err = tool(module, [*argv, "--json"], capsys)
    assert code == 0, err
    lines = [json.loads(line) for line in out.splitlines()]
    assert lines[-1]["type"] == "summary" and all(x["type"] != "summary" for x in lines[:-1])
    return lines[:-1], lines[-1]


def test_navdata_tool_decodes_every_option_to_what_the_emulator_sent(captured, files, capsys):
    """pcap (fragmented IPv4): one report per datagram, in order; full packets carry all 28 option
    layouts by name and a good checksum; the sample, the time and altitude options equal the
    emulator's recorded sample (float32 precision); the start request is counted, not decoded."""
    datagrams, _, truth, _ = captured
    packets, summary = json_lines(navdata_command, [files["pcap"]], capsys)
    assert len(packets) == len(datagrams) == summary["packets"]
    assert (summary["malformed"], summary["bad_checksums"], summary["triggers"]) == (0, 0, 1)
    assert summary["unknown_options"] == {}
    assert [p["header"]["seq"] for p in packets] == [navdata.parse_packet(d).seq for _, d in datagrams]
    names = [navdata_options.LAYOUTS[t].name for t in range(28)] + ["checksum"]
    full = [p for p in packets if len(p["options"]) == 29]
    assert len(full) > 100
    for p in full:
        assert [o["name"] for o in p["options"]] == names and p["checksum"]["ok"]
        s, sent = p["sample"], truth[p["header"]["seq"]]
        for name in ("roll", "pitch", "yaw"):
            assert s[name] == pytest.approx(getattr(sent, name), abs=1e-6)  # float32 mdeg
        for name in ("vx", "vy", "vz", "ax", "ay", "az"):
            assert s[name] == pytest.approx(getattr(sent, name), abs=1e-4)  # float32 mm/s, milli-g
        assert s["altitude"] == pytest.approx(sent.altitude, abs=5e-4)  # integer mm
        opts = {o["name"]: o for o in p["options"]}
        assert opts["time"]["fields"]["time"]["si"] == pytest.approx(sent.t_capture % 2048, abs=2e-6)
        assert opts["altitude"]["fields"]["altitude_raw"]["raw"] == round(sent.altitude * 1e3)
        assert opts["demo"]["fields"]["theta"]["si_unit"] == "rad"
        assert opts["pwm"]["fields"]["motor"]["raw"] == [0, 0, 0, 0]
        flags = p["header"]["state_flags"]
        assert "NAVDATA_DEMO" not in flags and "NAVDATA_BOOTSTRAP" not in flags  # full mode, configured
        assert ("FLYING" in flags) == sent.flying


def test_navdata_tool_reads_pcapng_raw_files_and_other_link_layers_alike(captured, files, capsys):
    """pcapng, a directory of raw packets (natural order), raw-IP and Linux-cooked pcaps: the same
    packets as the Ethernet pcap; a single raw packet file decodes as one full packet."""
    datagrams, chunks, _, _ = captured
    reference, _ = json_lines(navdata_command, [files["pcap"]], capsys)
    key = [(p["header"]["seq"], len(p["options"]), p["bytes"]) for p in reference]
    timeline, _ = _timeline(datagrams, chunks)
    others = [files["pcapng"], files["dir"],
              _write_pcap(files["tmp"] / "raw.pcap", timeline, linktype=101),
              _write_pcap(files["tmp"] / "sll.pcap", timeline, linktype=dpkt.pcap.DLT_LINUX_SLL)]
    for path in others:
        packets, _ = json_lines(navdata_command, [path], capsys)
        assert [(p["header"]["seq"], len(p["options"]), p["bytes"]) for p in packets] == key, path
    packets, summary = json_lines(navdata_command, [files["one"]], capsys)
    assert summary["kind"] == "raw" and len(packets) == 1 and len(packets[0]["options"]) == 29
    code, out, _ = tool(navdata_command, [files["one"]], capsys)
    assert code == 0 and "checksum ok" in out and "demo [0] 148 B: ctrl_state=" in out and "summary:" in out


def test_navdata_tool_reports_damage_without_failing(files, tmp_path, capsys):
    """A garbage file among raw packets is reported malformed, a flipped byte as a bad checksum
    (with both sums), an unknown tag as unknown; exit status 0."""
    good = Path(files["one"]).read_bytes()
    bad_cks = bytearray(good)
    bad_cks[40] ^= 0xFF
    unknown = navdata.build_packet(state=0, seq=9, options=(struct.pack("<HH", 77, 10) + bytes(6),))
    for name, data in (("a1.bin", good), ("a2.bin", b"garbage!" * 4), ("a3.bin", bytes(bad_cks)), ("a4.bin", unknown)):
        (tmp_path / name).write_bytes(data)
    packets, summary = json_lines(navdata_command, [str(tmp_path)], capsys)
    assert (summary["packets"], summary["malformed"], summary["bad_checksums"]) == (4, 1, 1)
    assert summary["unknown_options"] == {"77": 1}
    assert "magic" in packets[1]["error"]
    c = packets[2]["checksum"]
    assert c["ok"] is False and c["value"] != c["expected"]


def test_video_tool_reassembles_tcp_and_decodes_every_frame(captured, files, capsys):
    """Raw dump, pcap and pcapng (sequence numbers wrapping past 2^32, retransmissions, two
    segments out of order): the same frames, in order, each decoded; retransmitted bytes counted."""
    _, chunks, _, _ = captured
    raw_frames, raw_summary = json_lines(video_command, [files["raw_video"]], capsys)
    expected = video.PaveStreamParser().feed(b"".join(c for _, c in chunks))
    assert [(f["frame_number"], f["payload_size"]) for f in raw_frames] == \
        [(f.header.frame_number, f.header.payload_size) for f in expected]
    assert raw_frames[0]["frame_type"] == "IDR" and all(f["decoded"] for f in raw_frames)
    assert raw_summary["decoded"] == len(raw_frames) and raw_summary["dropped_headers"] == 0
    for path in (files["pcap"], files["pcapng"]):
        frames, summary = json_lines(video_command, [path], capsys)
        assert [(f["frame_number"], f["payload_size"], f["decoded"]) for f in frames] == \
            [(f["frame_number"], f["payload_size"], f["decoded"]) for f in raw_frames]
        (stream,) = summary["streams"]
        assert stream["retransmitted_bytes"] > 0 and stream["out_of_order_segments"] == 1
        assert stream["gap_bytes"] == 0 and stream["pieces"] == 1
        assert all(isinstance(f["t"], float) for f in frames)


def test_video_tool_splits_the_stream_at_a_hole_and_writes_pngs(captured, files, capsys, tmp_path):
    """A missing TCP segment loses only the frames it overlaps (no frame is made across the hole);
    --frames writes one PNG per decoded frame, equal to the image the emulator encoded."""
    _, _, _, images = captured
    raw_frames, _ = json_lines(video_command, [files["raw_video"]], capsys)
    frames, summary = json_lines(video_command, [files["hole"], "--frames", str(tmp_path / "png")], capsys)
    got = [(f["frame_number"], f["payload_size"]) for f in frames]
    want = [(f["frame_number"], f["payload_size"]) for f in raw_frames]
    assert set(got) < set(want) and len(want) - len(got) <= 2
    assert summary["streams"][0]["gap_bytes"] == files["hole_bytes"] and summary["streams"][0]["pieces"] == 2
    pngs = sorted(os.listdir(tmp_path / "png"))
    assert len(pngs) == summary["decoded"] > 0
    checked = 0
    for f in frames:
        source = images.get(f["frame_number"])
        if f.get("decoded") and source is not None:
            png = cv2.imread(f["image"], cv2.IMREAD_GRAYSCALE)
            assert png.shape == source.shape[:2]
            assert np.abs(png.astype(int) - source).mean() < 6.0  # x264 ultrafast on the render
            checked += 1
    assert checked >= 3
    code, out, _ = tool(video_command, [files["pcap"]], capsys)
    assert code == 0 and " IDR " in out and "640x368 -> 640x360" in out and "retransmitted" in out


@pytest.mark.parametrize("module", [navdata_command, video_command])
def test_bad_files_exit_2_naming_the_file_and_what_was_expected(module, files, tmp_path, capsys):
    """Missing file, random bytes, a truncated pcap, an unsupported link type, an empty directory,
    a capture without the traffic asked for: exit status 2 and a message naming the file."""
    junk = tmp_path / "junk.bin"
    junk.write_bytes(bytes(range(7, 200)))
    truncated = tmp_path / "cut.pcap"
    truncated.write_bytes(Path(files["pcap"]).read_bytes()[:10])
    usb = tmp_path / "usb.pcap"
    with open(usb, "wb") as fh:
        dpkt.pcap.Writer(fh, linktype=189).writepkt(b"\x00" * 40, ts=1.0)
    empty = tmp_path / "empty"
    empty.mkdir()
    only_other = _write_pcap(tmp_path / "other.pcap",
                             [(0.0, _udp_ip_packets(CLIENT, DRONE, 40000, 5556, b"AT*COMWDG=1\r", 1)[0])])
    cases = [(str(tmp_path / "missing.pcap"), "cannot read"), (str(junk), "expected"),
             (str(truncated), "not a readable pcap"), (str(usb), "link type 189"),
             (str(empty), "empty directory" if module is navdata_command else "a directory"),
             (only_other, "no navdata" if module is navdata_command else "no video")]
    for path, words in cases:
        code, out, err = tool(module, [path], capsys)
        assert code == 2, (path, out, err)
        assert os.path.basename(path) in err and words in err, err


def test_the_cli_table_lines_run_the_tools(files, monkeypatch, capsys):
    """With the two COMMANDS lines proposed for labdrone/executive/cli.py, ``labdrone navdata`` and
    ``labdrone video`` import their module on demand and return its exit status."""
    from types import MappingProxyType

    from labdrone.executive import cli

    monkeypatch.setattr(cli, "COMMANDS", MappingProxyType({
        **cli.COMMANDS,
        "navdata": ("labdrone.executive.navdata_command", "decode captured navdata (pcap/pcapng, raw packets)"),
        "video": ("labdrone.executive.video_command", "decode captured video (pcap/pcapng, raw TCP 5555 dump)"),
    }))
    assert cli.main(["navdata", files["one"], "--summary"]) == 0
    assert "1 packets, 1 decoded" in capsys.readouterr().out
    assert cli.main(["video", files["raw_video"], "--summary", "--no-decode"]) == 0
    assert "not decoded" in capsys.readouterr().out
    assert cli.main(["video", files["dir"]]) == 2
    assert "is not a video capture" in capsys.readouterr().err
