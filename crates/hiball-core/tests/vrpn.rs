//! VRPN: the message layer against the captured real sessions (`/work/shared/vrpn/*.pcap`,
//! annotated in `transcript.md`), and the server against a scripted client on 127.0.0.1.

use std::collections::BTreeMap;
use std::net::Ipv4Addr;
use std::path::PathBuf;

use hiball::server::wire::{self, Timestamp};

// ---------------------------------------------------------------------------------------------
// A small pcap reader: global header, per-packet headers, Ethernet / DLT_NULL / Linux SLL /
// raw IP link layers, IPv4, TCP (with per-direction reassembly by sequence number) and UDP.

fn capture_dir() -> PathBuf {
    if let Ok(dir) = std::env::var("HIBALL_VRPN_CAPTURES") {
        return PathBuf::from(dir);
    }
    // shared/ beside the repository (as CI lays it out), else /work/shared
    let beside = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/vrpn");
    if beside.is_dir() {
        beside
    } else {
        PathBuf::from("/work/shared/vrpn")
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
struct Endpoint {
    ip: Ipv4Addr,
    port: u16,
}

#[derive(Debug)]
enum Packet {
    Tcp { src: Endpoint, dst: Endpoint, seq: u32, syn: bool, payload: Vec<u8> },
    Udp { src: Endpoint, dst: Endpoint, payload: Vec<u8> },
}

struct Capture {
    packets: Vec<Packet>,
}

fn u16be(b: &[u8], at: usize) -> u16 {
    u16::from_be_bytes([b[at], b[at + 1]])
}
fn u32be(b: &[u8], at: usize) -> u32 {
    u32::from_be_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

fn read_pcap(name: &str) -> Capture {
    let path = capture_dir().join(name);
    let data = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(data.len() >= 24, "{name}: no global header");
    let magic = [data[0], data[1], data[2], data[3]];
    let le = match magic {
        [0xd4, 0xc3, 0xb2, 0xa1] | [0x4d, 0x3c, 0xb2, 0xa1] => true,
        [0xa1, 0xb2, 0xc3, 0xd4] | [0xa1, 0xb2, 0x3c, 0x4d] => false,
        _ => panic!("{name}: not a pcap file (magic {magic:02x?})"),
    };
    let rd32 = |b: &[u8], at: usize| {
        let a = [b[at], b[at + 1], b[at + 2], b[at + 3]];
        if le { u32::from_le_bytes(a) } else { u32::from_be_bytes(a) }
    };
    let linktype = rd32(&data, 20);
    let mut packets = Vec::new();
    let mut at = 24;
    while at + 16 <= data.len() {
        let incl = rd32(&data, at + 8) as usize;
        let frame = &data[at + 16..at + 16 + incl];
        at += 16 + incl;
        // Strip the link layer down to the IP packet.
        let ip = match linktype {
            0 => {
                // DLT_NULL: 4-byte address family in host order (2 = AF_INET).
                let fam = rd32(frame, 0);
                if fam != 2 && fam.swap_bytes() != 2 {
                    continue;
                }
                &frame[4..]
            }
            1 => {
                let mut off = 12;
                let mut ethertype = u16be(frame, off);
                while ethertype == 0x8100 {
                    off += 4;
                    ethertype = u16be(frame, off);
                }
                if ethertype != 0x0800 {
                    continue;
                }
                &frame[off + 2..]
            }
            113 => {
                if u16be(frame, 14) != 0x0800 {
                    continue;
                }
                &frame[16..]
            }
            276 => {
                if u16be(frame, 0) != 0x0800 {
                    continue;
                }
                &frame[20..]
            }
            12 | 101 => frame,
            other => panic!("{name}: unsupported link type {other}"),
        };
        if ip.len() < 20 || ip[0] >> 4 != 4 {
            continue;
        }
        let ihl = (ip[0] & 0x0f) as usize * 4;
        let total = match u16be(ip, 2) as usize {
            0 => ip.len(), // segmentation offload on loopback can leave it 0
            n => n.min(ip.len()),
        };
        let proto = ip[9];
        let src_ip = Ipv4Addr::new(ip[12], ip[13], ip[14], ip[15]);
        let dst_ip = Ipv4Addr::new(ip[16], ip[17], ip[18], ip[19]);
        let l4 = &ip[ihl..total];
        match proto {
            6 => {
                let off = (l4[12] >> 4) as usize * 4;
                packets.push(Packet::Tcp {
                    src: Endpoint { ip: src_ip, port: u16be(l4, 0) },
                    dst: Endpoint { ip: dst_ip, port: u16be(l4, 2) },
                    seq: u32be(l4, 4),
                    syn: l4[13] & 0x02 != 0,
                    payload: l4[off..].to_vec(),
                });
            }
            17 => packets.push(Packet::Udp {
                src: Endpoint { ip: src_ip, port: u16be(l4, 0) },
                dst: Endpoint { ip: dst_ip, port: u16be(l4, 2) },
                payload: l4[8..u16be(l4, 4) as usize].to_vec(),
            }),
            _ => {}
        }
    }
    Capture { packets }
}

impl Capture {
    /// The reassembled byte stream of each TCP direction (retransmissions dropped).
    fn tcp_streams(&self) -> BTreeMap<(Endpoint, Endpoint), Vec<u8>> {
        let mut next: BTreeMap<(Endpoint, Endpoint), u32> = BTreeMap::new();
        let mut out: BTreeMap<(Endpoint, Endpoint), Vec<u8>> = BTreeMap::new();
        for p in &self.packets {
            if let Packet::Tcp { src, dst, seq, syn, payload } = p {
                let key = (*src, *dst);
                if *syn {
                    next.insert(key, seq.wrapping_add(1));
                    continue;
                }
                if payload.is_empty() {
                    continue;
                }
                let expected = *next.entry(key).or_insert(*seq);
                let skip = expected.wrapping_sub(*seq) as usize;
                if (expected.wrapping_sub(*seq) as i32) < 0 {
                    panic!("TCP gap in capture at seq {seq}");
                }
                if skip < payload.len() {
                    out.entry(key).or_default().extend_from_slice(&payload[skip..]);
                    next.insert(key, seq.wrapping_add(payload.len() as u32));
                }
            }
        }
        out
    }
    fn udp(&self) -> Vec<(Endpoint, Endpoint, &[u8])> {
        self.packets
            .iter()
            .filter_map(|p| match p {
                Packet::Udp { src, dst, payload } => Some((*src, *dst, &payload[..])),
                _ => None,
            })
            .collect()
    }
}

/// The TCP stream from the endpoint whose port is `from_port`, or the one whose other end is.
fn stream_from(streams: &BTreeMap<(Endpoint, Endpoint), Vec<u8>>, pred: impl Fn(&Endpoint, &Endpoint) -> bool) -> Vec<u8> {
    let found: Vec<_> = streams.iter().filter(|((s, d), _)| pred(s, d)).collect();
    assert_eq!(found.len(), 1, "expected one matching stream, found {}", found.len());
    found[0].1.clone()
}

/// All messages of a stream after its cookie: (header, payload, the raw wire bytes).
fn messages(stream: &[u8]) -> Vec<(wire::Header, Vec<u8>, Vec<u8>)> {
    let mut at = wire::COOKIE_LEN;
    let mut out = Vec::new();
    while at < stream.len() {
        let (m, used) = wire::next_message(&stream[at..]).expect("valid").expect("whole message in capture");
        out.push((m.header, m.payload.to_vec(), stream[at..at + used].to_vec()));
        at += used;
    }
    out
}

/// Re-encode one captured message from its decoded fields with our encoder. `types` is the
/// sending peer's type table (from its descriptions), to pick the user-message encoder.
fn reencode(h: &wire::Header, payload: &[u8], types: &BTreeMap<i32, String>) -> Vec<u8> {
    let mut out = Vec::new();
    match h.msg_type {
        wire::SENDER_DESCRIPTION => {
            let name = wire::parse_name_payload(payload).unwrap();
            wire::encode_sender_description(&mut out, h.time, h.sender, name, h.seq).unwrap();
        }
        wire::TYPE_DESCRIPTION => {
            let name = wire::parse_name_payload(payload).unwrap();
            wire::encode_type_description(&mut out, h.time, h.sender, name, h.seq).unwrap();
        }
        wire::UDP_DESCRIPTION => {
            let (host, port) = wire::parse_udp_description(h, payload).unwrap();
            wire::encode_udp_description(&mut out, h.time, host, port, h.seq).unwrap();
        }
        t => match types.get(&t).map(String::as_str) {
            Some(wire::TYPE_POS_QUAT) => {
                let r = wire::decode_pos_quat(payload).unwrap();
                let mut m = [0u8; wire::POS_QUAT_MSG_LEN];
                wire::write_pos_quat_message(&mut m, h.time, h.sender, t, h.seq, &r).unwrap();
                out.extend_from_slice(&m);
            }
            Some(wire::TYPE_VELOCITY) | Some(wire::TYPE_ACCELERATION) => {
                let r = wire::decode_vel_quat(payload).unwrap();
                let mut m = [0u8; wire::VELOCITY_MSG_LEN];
                wire::write_vel_quat_message(&mut m, h.time, h.sender, t, h.seq, &r).unwrap();
                out.extend_from_slice(&m);
            }
            Some(wire::TYPE_PING) | Some(wire::TYPE_PONG) => {
                assert!(payload.is_empty());
                wire::encode_message(&mut out, h.time, h.sender, t, h.seq, &[]).unwrap();
            }
            other => panic!("unexpected type {t} ({other:?}) in capture"),
        },
    }
    out
}

/// Type and sender tables a peer announced.
fn tables(msgs: &[(wire::Header, Vec<u8>, Vec<u8>)]) -> (BTreeMap<i32, String>, BTreeMap<i32, String>) {
    let mut senders = BTreeMap::new();
    let mut types = BTreeMap::new();
    for (h, p, _) in msgs {
        match h.msg_type {
            wire::SENDER_DESCRIPTION => {
                senders.insert(h.sender, wire::parse_name_payload(p).unwrap().to_string());
            }
            wire::TYPE_DESCRIPTION => {
                types.insert(h.sender, wire::parse_name_payload(p).unwrap().to_string());
            }
            _ => {}
        }
    }
    (senders, types)
}

/// Compare our re-encoding of every message with the captured bytes. With `exact_pads`, the
/// pad bytes too (they are zero in our encoder; the C++ server leaves stale bytes there, §5).
/// Returns the number of messages compared.
fn check_stream(stream: &[u8], exact_pads: bool) -> usize {
    let msgs = messages(stream);
    let (_, types) = tables(&msgs);
    for (i, (h, p, raw)) in msgs.iter().enumerate() {
        let ours = reencode(h, p, &types);
        assert_eq!(ours.len(), raw.len(), "message {i}: wire length");
        let n = if exact_pads { raw.len() } else { wire::HEADER_LEN + h.payload_len };
        assert_eq!(ours[..n], raw[..n], "message {i} ({h:?}) differs");
        assert!(ours[n..].iter().all(|b| *b == 0), "our pads are zero");
    }
    msgs.len()
}

const CLIENT_TYPES: [&str; 23] = [
    "VRPN_Connection_Got_First_Connection",
    "VRPN_Connection_Got_Connection",
    "VRPN_Connection_Dropped_Connection",
    "VRPN_Connection_Dropped_Last_Connection",
    "vrpn_Tracker Pos_Quat",
    "vrpn_Tracker Velocity",
    "vrpn_Tracker Acceleration",
    "vrpn_Tracker To_Room",
    "vrpn_Tracker Unit_To_Sensor",
    "vrpn_Tracker Request_Tracker_To_Room",
    "vrpn_Tracker Request_Unit_To_Sensor",
    "vrpn_Tracker Workspace",
    "vrpn_Tracker Request_Tracker_Workspace",
    "vrpn_Tracker set_update_rate",
    "vrpn_Tracker Reset_Origin",
    "vrpn_Base text_message",
    "vrpn_Base ping_message",
    "vrpn_Base pong_message",
    "vrpn_Analog Channel",
    "vrpn_Button Change",
    "vrpn_Button States",
    "vrpn_Button Admin",
    "vrpn_Dial update",
];

// ---------------------------------------------------------------------------------------------
// The message layer against the captures.

#[test]
fn every_stream_opens_with_our_cookie() {
    let ours = wire::cookie(0).unwrap();
    for f in ["session-default-mode.pcap", "session-tcp-mode.pcap", "session-minimal-server.pcap"] {
        let streams = read_pcap(f).tcp_streams();
        assert_eq!(streams.len(), 2, "{f}: two TCP directions");
        for (k, s) in &streams {
            assert_eq!(s[..24], ours, "{f} {k:?}");
            assert_eq!(wire::parse_cookie(&s[..24]).unwrap(), wire::PeerCookie { minor: 38, log_mode: 0 });
        }
    }
}

#[test]
fn connection_request_matches_capture_and_the_call_back() {
    for f in ["session-default-mode.pcap", "session-minimal-server.pcap"] {
        let cap = read_pcap(f);
        let udp = cap.udp();
        let (src, dst, req) = udp.iter().find(|(_, d, _)| d.port == 3883).copied().expect("a request");
        let (host, port) = wire::parse_connection_request(req).unwrap();
        assert_eq!(host, "127.0.0.1");
        assert_eq!(req, &wire::encode_connection_request(Ipv4Addr::LOCALHOST, port)[..], "{f}: request bytes");
        assert_eq!(req.len(), 16);
        assert_eq!((src.ip, dst.ip), (Ipv4Addr::LOCALHOST, Ipv4Addr::LOCALHOST));
        // The server connected back to exactly that port: the stream to it starts with a cookie.
        let streams = cap.tcp_streams();
        let to_client = stream_from(&streams, |_, d| d.port == port);
        assert_eq!(to_client[..24], wire::cookie(0).unwrap());
    }
    // Session A's exact bytes, from transcript.md.
    assert_eq!(
        wire::encode_connection_request(Ipv4Addr::LOCALHOST, 37509),
        [0x31, 0x32, 0x37, 0x2e, 0x30, 0x2e, 0x30, 0x2e, 0x31, 0x20, 0x33, 0x37, 0x35, 0x30, 0x39, 0x00]
    );
}

#[test]
fn minimal_server_session_reencodes_byte_for_byte_pads_included() {
    let cap = read_pcap("session-minimal-server.pcap");
    let streams = cap.tcp_streams();
    // The server is the side that connected out (its stream goes to the requested port).
    let (_, port) = wire::parse_connection_request(cap.udp()[0].2).unwrap();
    let server = stream_from(&streams, |_, d| d.port == port);
    let client = stream_from(&streams, |s, _| s.port == port);
    let n = check_stream(&server, true);
    println!("session C: {n} server TCP messages exact, pads included");
    assert!(n >= 11, "UDP desc, sender, 4 types, >= 5 pongs: {n}");
    println!("session C: {} client TCP messages", check_stream(&client, false));
    // The UDP reports, whole datagrams, exactly.
    let msgs = messages(&server);
    let (senders, types) = tables(&msgs);
    assert_eq!(senders, BTreeMap::from([(0, "Tracker0".to_string())]));
    let mut datagrams = 0;
    for (_, d, dg) in cap.udp() {
        if d.port == 3883 {
            continue;
        }
        let mut ours = Vec::new();
        for m in wire::split_datagram(dg).unwrap() {
            ours.extend(reencode(&m.header, m.payload, &types));
        }
        assert_eq!(ours, dg);
        datagrams += 1;
    }
    assert!(datagrams >= 2);
    println!("session C: {datagrams} report datagrams exact");
}

#[test]
fn stock_server_sessions_reencode_byte_for_byte_except_stale_pads() {
    for f in ["session-default-mode.pcap", "session-tcp-mode.pcap"] {
        let cap = read_pcap(f);
        let streams = cap.tcp_streams();
        let mut total = 0;
        for s in streams.values() {
            total += check_stream(s, false);
        }
        assert!(total > 60, "{f}: {total} messages");
        println!("{f}: {total} TCP messages re-encoded");
        // Report datagrams carry no padding (88 and 96 bytes), so they match exactly.
        let server_types: Vec<_> = streams
            .values()
            .map(|s| tables(&messages(s)).1)
            .filter(|t| t.get(&18).map(String::as_str) == Some("vrpn_Forwarder_Brain start_forwarding"))
            .collect();
        assert_eq!(server_types.len(), 1, "{f}: the server's type table");
        for (_, d, dg) in cap.udp() {
            if d.port == 3883 {
                continue;
            }
            let mut ours = Vec::new();
            for m in wire::split_datagram(dg).unwrap() {
                ours.extend(reencode(&m.header, m.payload, &server_types[0]));
            }
            assert_eq!(ours, dg, "{f}: datagram");
        }
    }
}

/// Built from the literal values in protocol.md §10.2 / transcript session C, not from the
/// capture's decoded fields, so a symmetric decode/encode mistake (say, w first) would fail.
#[test]
#[allow(clippy::excessive_precision)] // the capture's time stamp, as printed
fn pos_quat_and_velocity_from_literal_values_match_capture() {
    let cap = read_pcap("session-minimal-server.pcap");
    let (_, d, dg) = cap.udp().into_iter().find(|(_, d, _)| d.port != 3883).unwrap();
    assert_eq!(d.port, 52742, "the UDP port the client announced");
    assert_eq!(dg.len(), 560);
    let t = Timestamp::from_unix_s(1797056932.787950);
    assert_eq!(t, Timestamp { secs: 1797056932, usecs: 787950 });
    // The transcript prints the values to 6 digits; take the exact doubles from the capture
    // but check that they mean what the independent decoder said (w last).
    let first = wire::decode_pos_quat(&dg[24..88]).unwrap();
    let lit_pos = [-0.725682, 0.68803, 0.5];
    let lit_quat = [0.0, 0.0, 0.201615, -0.979465];
    for (got, want) in first.position_m.iter().zip(lit_pos).chain(first.quat_xyzw.iter().zip(lit_quat)) {
        assert!((got - want).abs() < 1e-6, "{first:?}");
    }
    let pos_q = |sensor, z| wire::PosQuat {
        sensor,
        position_m: [first.position_m[0], first.position_m[1], z],
        quat_xyzw: first.quat_xyzw,
    };
    let vel = |sensor| wire::VelQuat { sensor, linear: [0.0; 3], quat_xyzw: [0.0, 0.0, 0.0, 1.0], dt_s: 0.1 };
    let mut ours = Vec::new();
    for (sensor, z) in [(0, 0.5), (1, 1.5)] {
        let mut m = [0u8; wire::POS_QUAT_MSG_LEN];
        wire::write_pos_quat_message(&mut m, t, 0, 0, 0, &pos_q(sensor, z)).unwrap();
        ours.extend_from_slice(&m);
        let mut v = [0u8; wire::VELOCITY_MSG_LEN];
        wire::write_vel_quat_message(&mut v, t, 0, 1, 0, &vel(sensor)).unwrap();
        ours.extend_from_slice(&v);
        wire::write_vel_quat_message(&mut v, t, 0, 2, 0, &vel(sensor)).unwrap();
        ours.extend_from_slice(&v);
    }
    assert_eq!(ours, dg);
    // The worked example of protocol.md §10.2, byte for byte.
    let example: [u8; 88] = [
        0x00, 0x00, 0x00, 0x58, 0x6b, 0x1c, 0xe9, 0xa4, 0x00, 0x0c, 0x05, 0xee, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0,
        0, 0, 0, 0, 0, 0, 0, 0, 0xbf, 0xe7, 0x38, 0xc9, 0xa2, 0xe0, 0xb3, 0x59, 0x3f, 0xe6, 0x04, 0x57, 0xd7,
        0x78, 0x47, 0xfe, 0x3f, 0xe0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0x3f, 0xc9,
        0xce, 0x83, 0x9f, 0x0b, 0xdc, 0x41, 0xbf, 0xef, 0x57, 0xc6, 0xbf, 0xf2, 0x85, 0xd5,
    ];
    assert_eq!(ours[..88], example);
    // Stock NULL tracker (session A): identity, dt = 1, sender 1, types 4/5/6, seq counting.
    let cap = read_pcap("session-default-mode.pcap");
    let (_, _, dg) = cap.udp().into_iter().find(|(_, d, _)| d.port != 3883).unwrap();
    let t = Timestamp { secs: 1797056798, usecs: 742563 };
    let mut ours = Vec::new();
    let id = [0.0, 0.0, 0.0, 1.0];
    for s in 0..2 {
        let mut m = [0u8; wire::POS_QUAT_MSG_LEN];
        let pq = wire::PosQuat { sensor: s, position_m: [0.0; 3], quat_xyzw: id };
        wire::write_pos_quat_message(&mut m, t, 1, 4, 3 * s as u32, &pq).unwrap();
        ours.extend_from_slice(&m);
        let vq = wire::VelQuat { sensor: s, linear: [0.0; 3], quat_xyzw: id, dt_s: 1.0 };
        let mut v = [0u8; wire::VELOCITY_MSG_LEN];
        wire::write_vel_quat_message(&mut v, t, 1, 5, 3 * s as u32 + 1, &vq).unwrap();
        ours.extend_from_slice(&v);
        wire::write_vel_quat_message(&mut v, t, 1, 6, 3 * s as u32 + 2, &vq).unwrap();
        ours.extend_from_slice(&v);
    }
    assert_eq!(ours, dg);
}

#[test]
fn minimal_server_descriptions_from_literal_values_match_capture() {
    let cap = read_pcap("session-minimal-server.pcap");
    let streams = cap.tcp_streams();
    let server = stream_from(&streams, |_, d| d.port == 32903);
    // The first 304-byte segment after the cookie: UDP description and the four descriptions.
    let ts = |us| Timestamp { secs: 1797056932, usecs: us };
    let mut ours = Vec::new();
    wire::encode_udp_description(&mut ours, ts(756315), Ipv4Addr::LOCALHOST, 36379, 0).unwrap();
    wire::encode_sender_description(&mut ours, ts(756337), 0, "Tracker0", 0).unwrap();
    wire::encode_type_description(&mut ours, ts(756340), 0, wire::TYPE_POS_QUAT, 0).unwrap();
    wire::encode_type_description(&mut ours, ts(756342), 1, wire::TYPE_VELOCITY, 0).unwrap();
    wire::encode_type_description(&mut ours, ts(756344), 2, wire::TYPE_ACCELERATION, 0).unwrap();
    wire::encode_type_description(&mut ours, ts(756345), 3, wire::TYPE_PONG, 0).unwrap();
    assert_eq!(ours.len(), 304);
    assert_eq!(server[24..24 + 304], ours[..]);
    // Then a pong: sender 0 ("Tracker0"), type 3 ("vrpn_Base pong_message"), empty payload.
    let mut pong = Vec::new();
    wire::encode_message(&mut pong, ts(756593), 0, 3, 0, &[]).unwrap();
    assert_eq!(server[24 + 304..24 + 304 + 24], pong[..]);
}

#[test]
fn stock_client_messages_decode_to_the_transcripts_fields() {
    for (f, default_mode) in [("session-default-mode.pcap", true), ("session-tcp-mode.pcap", false)] {
        let cap = read_pcap(f);
        let streams = cap.tcp_streams();
        let client = if default_mode {
            let (_, port) = wire::parse_connection_request(cap.udp()[0].2).unwrap();
            stream_from(&streams, |s, _| s.port == port)
        } else {
            stream_from(&streams, |_, d| d.port == 3883)
        };
        let msgs = messages(&client);
        // Default mode: the first message is the client's UDP description.
        let (h, p, _) = &msgs[0];
        if default_mode {
            assert_eq!(h.msg_type, wire::UDP_DESCRIPTION);
            assert_eq!(wire::parse_udp_description(h, p).unwrap(), (Ipv4Addr::LOCALHOST, 43759));
            // and the server's reports went to that port
            assert!(cap.udp().iter().any(|(_, d, _)| d.port == 43759));
        } else {
            assert!(msgs.iter().all(|(h, _, _)| h.msg_type != wire::UDP_DESCRIPTION), "{f}");
        }
        let (senders, types) = tables(&msgs);
        assert_eq!(senders.get(&0).map(String::as_str), Some("VRPN Control"));
        assert_eq!(senders.get(&1).map(String::as_str), Some("Tracker0"));
        for (i, name) in CLIENT_TYPES.iter().enumerate() {
            assert_eq!(types.get(&(i as i32)).map(String::as_str), Some(*name), "{f}: type {i}");
        }
        let pings: Vec<_> =
            msgs.iter().filter(|(h, _, _)| types.get(&h.msg_type).map(String::as_str) == Some(wire::TYPE_PING)).collect();
        assert!(pings.len() >= 5, "{f}: {} pings", pings.len());
        for (h, p, _) in pings {
            assert_eq!((h.sender, h.msg_type, h.payload_len), (1, 16, 0));
            assert!(p.is_empty());
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The server, against a scripted client on 127.0.0.1 that replays the stock client's bytes.

use hiball::server::{ClientMode, TrackerReport, VrpnConfig, VrpnServer};
use std::io::{Read, Write};
use std::net::{SocketAddrV4, TcpListener, TcpStream, UdpSocket};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// What the stock client sent after its cookie, from the captures: (default mode, tcp mode).
fn stock_client_bytes(default_mode: bool) -> Vec<u8> {
    let s = if default_mode {
        stream_from(&read_pcap("session-default-mode.pcap").tcp_streams(), |s, _| s.port == 37509)
    } else {
        stream_from(&read_pcap("session-tcp-mode.pcap").tcp_streams(), |_, d| d.port == 3883)
    };
    s[wire::COOKIE_LEN..].to_vec()
}

struct TestClient {
    tcp: TcpStream,
    udp: Option<UdpSocket>,
    buf: Vec<u8>,
    cookie_ok: bool,
    types: BTreeMap<i32, String>,
    senders: BTreeMap<i32, String>,
    pongs: usize,
    /// (arrived by UDP, header, pose, velocity)
    reports: Vec<(bool, wire::Header, wire::PosQuat)>,
    velocities: Vec<wire::VelQuat>,
    eof: bool,
}

impl TestClient {
    fn new(tcp: TcpStream, udp: Option<UdpSocket>) -> Self {
        tcp.set_read_timeout(Some(Duration::from_millis(10))).unwrap();
        if let Some(u) = &udp {
            u.set_read_timeout(Some(Duration::from_millis(10))).unwrap();
        }
        TestClient {
            tcp,
            udp,
            buf: Vec::new(),
            cookie_ok: false,
            types: BTreeMap::new(),
            senders: BTreeMap::new(),
            pongs: 0,
            reports: Vec::new(),
            velocities: Vec::new(),
            eof: false,
        }
    }

    /// `Tracker0@tcp://127.0.0.1:port`: connect, cookie, then the stock client's messages.
    fn tcp_mode(port: u16) -> Self {
        let mut tcp = TcpStream::connect(("127.0.0.1", port)).unwrap();
        tcp.write_all(&wire::cookie(0).unwrap()).unwrap();
        tcp.write_all(&stock_client_bytes(false)).unwrap();
        TestClient::new(tcp, None)
    }

    /// `Tracker0@127.0.0.1:port`: listen, send UDP requests until called back, then cookie, our
    /// UDP description and the rest of the stock client's messages.
    fn default_mode(port: u16, repeat_requests: usize) -> Self {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        listener.set_nonblocking(true).unwrap();
        let listen_port = listener.local_addr().unwrap().port();
        let reports = UdpSocket::bind("127.0.0.1:0").unwrap();
        let req = wire::encode_connection_request(Ipv4Addr::LOCALHOST, listen_port);
        let sender = UdpSocket::bind("127.0.0.1:0").unwrap();
        let deadline = Instant::now() + Duration::from_secs(10);
        let mut last_sent: Option<Instant> = None;
        let tcp = loop {
            assert!(Instant::now() < deadline, "no call-back");
            if last_sent.is_none_or(|t| t.elapsed() > Duration::from_millis(500)) {
                for _ in 0..repeat_requests {
                    sender.send_to(&req, ("127.0.0.1", port)).unwrap();
                }
                last_sent = Some(Instant::now());
            }
            match listener.accept() {
                Ok((s, _)) => break s,
                Err(_) => std::thread::sleep(Duration::from_millis(5)),
            }
        };
        tcp.set_nonblocking(false).unwrap();
        let mut tcp = tcp;
        tcp.write_all(&wire::cookie(0).unwrap()).unwrap();
        // Replace the captured UDP description (first message) with one naming our port.
        let stock = stock_client_bytes(true);
        let (first, used) = wire::next_message(&stock).unwrap().unwrap();
        assert_eq!(first.header.msg_type, wire::UDP_DESCRIPTION);
        let mut ours = Vec::new();
        let udp_port = reports.local_addr().unwrap().port();
        wire::encode_udp_description(&mut ours, first.header.time, Ipv4Addr::LOCALHOST, udp_port, 0).unwrap();
        ours.extend_from_slice(&stock[used..]);
        tcp.write_all(&ours).unwrap();
        // Keep the listener alive only as long as needed; the server calls back once.
        drop(listener);
        TestClient::new(tcp, Some(reports))
    }

    fn handle(&mut self, via_udp: bool, h: wire::Header, payload: &[u8]) {
        match h.msg_type {
            wire::SENDER_DESCRIPTION => {
                self.senders.insert(h.sender, wire::parse_name_payload(payload).unwrap().into());
            }
            wire::TYPE_DESCRIPTION => {
                self.types.insert(h.sender, wire::parse_name_payload(payload).unwrap().into());
            }
            t => {
                // As the stock client: a user message needs a described type and sender (§6).
                let name = self.types.get(&t).unwrap_or_else(|| panic!("type {t} used before its description"));
                assert_eq!(self.senders.get(&h.sender).map(String::as_str), Some("Tracker0"));
                match name.as_str() {
                    wire::TYPE_POS_QUAT => self.reports.push((via_udp, h, wire::decode_pos_quat(payload).unwrap())),
                    wire::TYPE_VELOCITY => self.velocities.push(wire::decode_vel_quat(payload).unwrap()),
                    wire::TYPE_PONG => {
                        assert!(payload.is_empty());
                        self.pongs += 1;
                    }
                    other => panic!("unexpected message type {other}"),
                }
            }
        }
    }

    /// Read what has arrived (TCP and UDP) for about 10-20 ms.
    fn poll(&mut self) {
        let mut chunk = [0u8; 65536];
        match self.tcp.read(&mut chunk) {
            Ok(0) => self.eof = true,
            Ok(n) => self.buf.extend_from_slice(&chunk[..n]),
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {}
            Err(_) => self.eof = true,
        }
        let mut at = 0;
        if !self.cookie_ok && self.buf.len() >= 24 {
            assert_eq!(self.buf[..24], wire::cookie(0).unwrap(), "server cookie");
            self.cookie_ok = true;
            at = 24;
        }
        if self.cookie_ok {
            while let Some((m, used)) = wire::next_message(&self.buf[at..]).unwrap() {
                let (h, p) = (m.header, m.payload.to_vec());
                self.handle(false, h, &p);
                at += used;
            }
            self.buf.drain(..at);
        }
        if let Some(u) = self.udp.take() {
            let mut dg = [0u8; 2048];
            while let Ok(n) = u.recv(&mut dg) {
                assert!(n <= wire::MAX_DATAGRAM_LEN, "datagram of {n} bytes");
                for m in wire::split_datagram(&dg[..n]).unwrap() {
                    let (h, p) = (m.header, m.payload.to_vec());
                    self.handle(true, h, &p);
                }
                u.set_read_timeout(Some(Duration::from_millis(1))).unwrap();
            }
            u.set_read_timeout(Some(Duration::from_millis(10))).unwrap();
            self.udp = Some(u);
        }
    }

    fn poll_until(&mut self, what: &str, mut done: impl FnMut(&Self) -> bool) {
        let deadline = Instant::now() + Duration::from_secs(10);
        while !done(self) {
            assert!(Instant::now() < deadline, "timed out waiting for {what}");
            self.poll();
        }
    }
}

fn report(sensor: u16, k: u32) -> TrackerReport {
    let a = 0.1 * k as f64;
    TrackerReport {
        sensor,
        t_unix_s: 1797056932.78795 + 0.0005 * k as f64,
        position_m: [-0.725682 + a, 0.68803, 1.5 + sensor as f64],
        quat_xyzw: [0.0, 0.0, (0.3f64).sin(), (0.3f64).cos()],
        velocity_m_per_s: [0.25, -0.5, 0.125],
        angular_velocity_rad_per_s: [0.0, 0.0, 2.0],
    }
}

fn check_report(got: &wire::PosQuat, h: &wire::Header, want: &TrackerReport) {
    assert_eq!(got.sensor, want.sensor as i32);
    assert_eq!(got.position_m, want.position_m);
    assert_eq!(got.quat_xyzw, want.quat_xyzw);
    assert_eq!(h.time, Timestamp::from_unix_s(want.t_unix_s));
    assert_eq!(h.payload_len, 64);
}

type Log = Arc<Mutex<Vec<String>>>;

fn server_with_log(config: VrpnConfig) -> (VrpnServer, Log) {
    let log: Log = Arc::new(Mutex::new(Vec::new()));
    let l = log.clone();
    let config = VrpnConfig { log: Arc::new(move |s: &str| l.lock().unwrap().push(s.to_string())), ..config };
    (VrpnServer::bind_with(Ipv4Addr::LOCALHOST, 0, config).unwrap(), log)
}

/// Publish `r` every 2 ms until `client` has it (a report published before the server has
/// registered the client is not for that client).
fn publish_until_received(server: &VrpnServer, clients: &mut [&mut TestClient], r: &TrackerReport) {
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        server.publish(r).unwrap();
        for c in clients.iter_mut() {
            c.poll();
        }
        let t = Timestamp::from_unix_s(r.t_unix_s);
        if clients.iter().all(|c| c.reports.iter().any(|(_, h, p)| h.time == t && p.sensor == r.sensor as i32)) {
            return;
        }
        assert!(Instant::now() < deadline, "report never arrived");
    }
}

fn wait_for(what: &str, mut cond: impl FnMut() -> bool) {
    let deadline = Instant::now() + Duration::from_secs(10);
    while !cond() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn tcp_mode_client_gets_descriptions_pongs_and_reports_on_tcp() {
    let (server, _log) = server_with_log(VrpnConfig::default());
    assert_ne!(server.port(), 0);
    let mut c = TestClient::tcp_mode(server.port());
    // The replayed stock stream carries one ping; the server answers it.
    c.poll_until("a pong", |c| c.pongs >= 1);
    assert_eq!(c.senders.get(&0).map(String::as_str), Some("Tracker0"));
    let r0 = report(0, 1);
    let r1 = report(1, 1);
    server.publish(&r0).unwrap();
    server.publish(&r1).unwrap();
    c.poll_until("two reports", |c| c.reports.len() >= 2);
    assert!(c.reports.iter().all(|(udp, _, _)| !udp), "tcp:// clients get everything on TCP");
    check_report(&c.reports[0].2, &c.reports[0].1, &r0);
    check_report(&c.reports[1].2, &c.reports[1].1, &r1);
    let v = c.velocities[0];
    assert_eq!(v.linear, r0.velocity_m_per_s);
    assert_eq!(v.dt_s, 0.01);
    assert!((v.quat_xyzw[2] - (0.5 * 2.0 * 0.01f64).sin()).abs() < 1e-15);
    let stats = server.clients();
    assert_eq!(stats.len(), 1);
    assert_eq!(stats[0].mode, ClientMode::TcpOnly);
    assert_eq!(stats[0].udp_target, None);
}

#[test]
fn default_mode_call_back_reports_by_udp_and_duplicate_requests_ignored() {
    let (server, _log) = server_with_log(VrpnConfig::default());
    // Each round of requests sends the datagram three times, as a re-sending client would.
    let mut c = TestClient::default_mode(server.port(), 3);
    c.poll_until("a pong", |c| c.pongs >= 1);
    let r = report(0, 7);
    publish_until_received(&server, &mut [&mut c], &r);
    let (via_udp, h, p) = c.reports.last().copied().unwrap();
    assert!(via_udp, "reports go by UDP once the client announced its port");
    check_report(&p, &h, &r);
    let s = server.stats();
    assert_eq!((s.clients, s.clients_total), (1, 1), "one connection despite repeated requests");
    let port = c.udp.as_ref().unwrap().local_addr().unwrap().port();
    assert_eq!(server.clients()[0].udp_target, Some(SocketAddrV4::new(Ipv4Addr::LOCALHOST, port)));
}

#[test]
fn default_mode_without_udp_sends_reports_on_tcp() {
    let (server, _log) = server_with_log(VrpnConfig { use_udp: false, ..VrpnConfig::default() });
    let mut c = TestClient::default_mode(server.port(), 1);
    let r = report(0, 3);
    publish_until_received(&server, &mut [&mut c], &r);
    assert!(c.reports.iter().all(|(udp, _, _)| !udp));
}

#[test]
fn two_clients_each_get_every_report() {
    let (server, _log) = server_with_log(VrpnConfig::default());
    let mut a = TestClient::tcp_mode(server.port());
    let mut b = TestClient::default_mode(server.port(), 1);
    wait_for("two clients", || server.stats().clients == 2);
    let first = report(0, 1);
    publish_until_received(&server, &mut [&mut a, &mut b], &first);
    for k in 10..20 {
        server.publish(&report((k % 2) as u16, k)).unwrap();
    }
    for c in [&mut a, &mut b] {
        c.poll_until("ten reports", |c| {
            (10..20).all(|k| {
                let t = Timestamp::from_unix_s(report(0, k).t_unix_s);
                c.reports.iter().any(|(_, h, _)| h.time == t)
            })
        });
        for k in 10..20 {
            let want = report((k % 2) as u16, k);
            let t = Timestamp::from_unix_s(want.t_unix_s);
            let (_, h, p) = c.reports.iter().find(|(_, h, _)| h.time == t).unwrap();
            check_report(p, h, &want);
        }
    }
}

#[test]
fn garbage_from_one_client_drops_it_and_the_other_keeps_receiving() {
    let (server, log) = server_with_log(VrpnConfig::default());
    let mut good = TestClient::tcp_mode(server.port());
    publish_until_received(&server, &mut [&mut good], &report(0, 1));
    // A bad cookie.
    let mut bad_cookie = TcpStream::connect(("127.0.0.1", server.port())).unwrap();
    bad_cookie.write_all(b"vrpn: ver. 06.07  0\0\0\0\0\0").unwrap();
    // A good cookie followed by a header whose length word is below 24.
    let mut garbage = TcpStream::connect(("127.0.0.1", server.port())).unwrap();
    garbage.write_all(&wire::cookie(0).unwrap()).unwrap();
    garbage.write_all(&[0, 0, 0, 5, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20]).unwrap();
    // A malformed UDP connection request: ignored, counted.
    UdpSocket::bind("127.0.0.1:0").unwrap().send_to(b"hello there\0", ("127.0.0.1", server.port())).unwrap();
    wait_for("two drops", || server.stats().clients_dropped == 2);
    wait_for("the bad request", || server.stats().bad_requests == 1);
    for s in [&mut bad_cookie, &mut garbage] {
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let mut rest = Vec::new();
        // The server closed it: reading ends (after its cookie and descriptions).
        let _ = s.read_to_end(&mut rest);
    }
    let lines = log.lock().unwrap().clone();
    let dropped: Vec<_> = lines.iter().filter(|l| l.contains("dropped")).collect();
    assert_eq!(dropped.len(), 2, "one line per dropped client: {lines:?}");
    assert!(dropped.iter().any(|l| l.contains("bad cookie")), "{lines:?}");
    assert!(dropped.iter().any(|l| l.contains("length word 5")), "{lines:?}");
    assert!(lines.iter().any(|l| l.contains("hello there")), "{lines:?}");
    // The good client is still served.
    publish_until_received(&server, &mut [&mut good], &report(0, 99));
    assert!(!good.eof);
    assert_eq!(server.stats().clients, 1);
}

#[test]
fn a_client_that_never_reads_stays_bounded_and_is_dropped_after_stalling() {
    let capacity = 16;
    let config = VrpnConfig { queue_capacity: capacity, stall_timeout_s: 1.0, ..VrpnConfig::default() };
    let (server, log) = server_with_log(config);
    // A UDP-report client, read only now and then (its TCP carries only pongs).
    let mut good = TestClient::default_mode(server.port(), 1);
    publish_until_received(&server, &mut [&mut good], &report(0, 1));
    // A tcp:// client that sends its cookie and then never reads.
    let mut stuck = TcpStream::connect(("127.0.0.1", server.port())).unwrap();
    stuck.write_all(&wire::cookie(0).unwrap()).unwrap();
    wait_for("two clients", || server.stats().clients == 2);
    let stuck_peer = stuck.local_addr().unwrap();
    // Publish until the kernel's socket buffers are full, the writer stalls and the stall
    // timeout drops the client; the queue stays within its capacity all along.
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut k = 0u32;
    let mut last_seen = None;
    loop {
        for _ in 0..1000 {
            server.publish(&report(0, k)).unwrap();
            k = k.wrapping_add(1);
        }
        let stats = server.clients();
        for c in &stats {
            assert!(c.queued <= capacity, "queue over capacity: {c:?}");
        }
        match stats.iter().find(|c| c.peer == stuck_peer) {
            Some(s) => last_seen = Some(*s),
            None => break,
        }
        assert!(Instant::now() < deadline, "the stalled client was never dropped: {last_seen:?}");
        good.poll();
        std::thread::sleep(Duration::from_millis(1));
    }
    let last_seen = last_seen.expect("seen connected");
    assert!(last_seen.reports_dropped > 0, "{last_seen:?}");
    assert!(server.stats().reports_dropped >= last_seen.reports_dropped);
    assert_eq!(server.stats().clients, 1);
    let lines = log.lock().unwrap().clone();
    let stalled: Vec<_> = lines.iter().filter(|l| l.contains("stalled")).collect();
    assert_eq!(stalled.len(), 1, "{lines:?}");
    assert!(stalled[0].contains(&stuck_peer.to_string()), "{lines:?}");
    let last = report(1, 424242);
    publish_until_received(&server, &mut [&mut good], &last);
    drop(stuck);
}

#[test]
fn shutdown_closes_clients_and_frees_the_port() {
    let (server, _log) = server_with_log(VrpnConfig::default());
    let port = server.port();
    let mut c = TestClient::tcp_mode(port);
    c.poll_until("a pong", |c| c.pongs >= 1);
    server.shutdown();
    c.poll_until("EOF", |c| c.eof);
    // Both sockets are free again.
    let again = VrpnServer::bind(Ipv4Addr::LOCALHOST, port).unwrap();
    assert_eq!(again.port(), port);
}

#[test]
fn bad_configuration_is_refused() {
    for config in [
        VrpnConfig { queue_capacity: 0, ..VrpnConfig::default() },
        VrpnConfig { device: String::new(), ..VrpnConfig::default() },
        VrpnConfig { stall_timeout_s: f64::NAN, ..VrpnConfig::default() },
    ] {
        assert!(VrpnServer::bind_with(Ipv4Addr::LOCALHOST, 0, config).is_err());
    }
    let server = VrpnServer::bind(Ipv4Addr::LOCALHOST, 0).unwrap();
    let mut r = report(0, 0);
    r.position_m[0] = f64::NAN;
    assert!(server.publish(&r).is_err());
}

#[test]
fn clients_leaving_are_disconnects_not_drops() {
    let (server, log) = server_with_log(VrpnConfig::default());
    for round in 0..3u32 {
        let mut c = TestClient::tcp_mode(server.port());
        publish_until_received(&server, &mut [&mut c], &report(0, 1000 * round));
        drop(c);
        // Keep publishing while it goes, so the writer meets the closed socket too.
        wait_for("the client gone", || {
            server.publish(&report(0, 1000 * round + 1)).unwrap();
            server.stats().clients == 0
        });
    }
    let s = server.stats();
    assert_eq!((s.clients_total, s.clients_dropped), (3, 0), "{s:?}");
    let lines = log.lock().unwrap().clone();
    assert_eq!(lines.iter().filter(|l| l.contains("disconnected")).count(), 3, "{lines:?}");
    assert!(!lines.iter().any(|l| l.contains("dropped")), "{lines:?}");
}

#[test]
fn simulation_served_in_real_time_reaches_a_client_near_the_truth() {
    use hiball::ceiling::Ceiling;
    use hiball::motion::{generated_path, Room};
    use hiball::server::serve;
    use hiball::sim::{session_options, start_for_run, Lab, LabConfig, RunOptions};
    use hiball::tracker::TrackerConfig;
    use std::sync::atomic::AtomicBool;

    let (server, _log) = server_with_log(VrpnConfig::default());
    let mut client = TestClient::tcp_mode(server.port());
    client.poll_until("a pong", |c| c.pongs >= 1);
    let ceiling = Ceiling::unc_default();
    let room = Room::centred([2.7, 1.9], [4.4, 3.0], ceiling.height_m());
    let path = generated_path("walk", 2.0, 3, &room).unwrap();
    let lab = Lab::new(ceiling, vec![path], LabConfig::default()).unwrap();
    // From nothing (acquisition, then the probation): ≈ 0.25 s before the first pose in lock.
    let opts = RunOptions { duration_s: 1.0, ..RunOptions::default() };
    let stop = AtomicBool::new(false);
    let started = Instant::now();
    let (summary, lab) = std::thread::scope(|s| {
        let run = s.spawn(|| {
            let mut lab = lab;
            let mut tracker = start_for_run(&lab, TrackerConfig::default(), &opts, None).unwrap();
            let session = session_options(&lab, &opts, true);
            let summary = serve(&mut lab, &mut tracker, &session, &server, &stop).unwrap();
            (summary, lab)
        });
        while !run.is_finished() {
            client.poll();
        }
        run.join().unwrap()
    });
    // Paced by the simulated clock: it cannot finish before the simulated time has passed.
    assert!(started.elapsed().as_secs_f64() >= 0.9 * summary.sim_duration_s, "{summary:?}");
    assert!(summary.sim_duration_s > 0.9, "{summary:?}");
    // Every estimate in lock is published; the ones before acquisition's pose is confirmed (the
    // tracker's probation and geometry window) are not.
    assert_eq!(summary.published + summary.unlocked, summary.steps, "{summary:?}");
    assert!(summary.unlocked > 0 && summary.unlocked * 5 < summary.steps, "{summary:?}");
    let published = summary.published as usize;
    client.poll_until("every estimate", |c| c.reports.len() >= published);
    assert_eq!(client.reports.len(), published, "one Pos_Quat per estimate");
    assert_eq!(client.velocities.len(), published);
    // The last poses are the tracker's, near the truth at the report's own time.
    for (_, h, p) in &client.reports[published - 50..] {
        assert_eq!(p.sensor, 0);
        let t_sim = h.time.to_unix_s() - summary.unix_from_sim_offset_s;
        let truth = lab.truth().world_from_ball(0, t_sim);
        let d = truth.translation.vector - nalgebra::Vector3::from(p.position_m);
        assert!(d.norm() < 0.01, "position error {} m at t = {t_sim}", d.norm());
        let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            p.quat_xyzw[3],
            p.quat_xyzw[0],
            p.quat_xyzw[1],
            p.quat_xyzw[2],
        ));
        assert!(q.angle_to(&truth.rotation) < 0.01, "orientation error {} rad", q.angle_to(&truth.rotation));
    }
}

proptest::proptest! {
    /// Framing round trip: any messages, concatenated and cut into arbitrary TCP segments,
    /// come back out whole and in order (the reader's loop).
    #[test]
    fn framing_survives_any_segmentation(
        msgs in proptest::collection::vec((proptest::collection::vec(0u8..=255, 0..200), -5i32..40, -5i32..40, 0u32..1_000_000), 1..20),
        cuts in proptest::collection::vec(1usize..300, 1..40),
    ) {
        let mut stream = Vec::new();
        for (payload, sender, ty, us) in &msgs {
            wire::encode_message(&mut stream, Timestamp { secs: 1, usecs: *us }, *sender, *ty, 0, payload).unwrap();
        }
        proptest::prop_assert_eq!(stream.len() % 8, 0);
        let mut buf = Vec::new();
        let mut got = Vec::new();
        let mut at = 0;
        let mut cut = cuts.iter().cycle();
        while at < stream.len() {
            let n = (*cut.next().unwrap()).min(stream.len() - at);
            buf.extend_from_slice(&stream[at..at + n]);
            at += n;
            let mut used_total = 0;
            while let Some((m, used)) = wire::next_message(&buf[used_total..]).unwrap() {
                got.push((m.payload.to_vec(), m.header.sender, m.header.msg_type, m.header.time.usecs));
                used_total += used;
            }
            buf.drain(..used_total);
        }
        proptest::prop_assert!(buf.is_empty());
        proptest::prop_assert_eq!(got, msgs);
    }
}

#[test]
fn the_stock_client_dribbled_one_byte_at_a_time_is_served() {
    let (server, log) = server_with_log(VrpnConfig::default());
    let mut tcp = TcpStream::connect(("127.0.0.1", server.port())).unwrap();
    tcp.set_nodelay(true).unwrap();
    let mut bytes = wire::cookie(0).unwrap().to_vec();
    bytes.extend(stock_client_bytes(false));
    for b in &bytes {
        tcp.write_all(std::slice::from_ref(b)).unwrap();
    }
    let mut c = TestClient::new(tcp, None);
    c.poll_until("a pong", |c| c.pongs >= 1);
    assert_eq!(server.stats().clients_dropped, 0, "{:?}", log.lock().unwrap());
}

/// Idle connections must cost nothing but our cookie: no descriptions and no reports go to a
/// peer before its valid cookie (they used to stream reports to it until the handshake timeout).
#[test]
fn no_reports_to_a_peer_before_its_cookie() {
    let (server, _log) = server_with_log(VrpnConfig::default());
    let mut idle = TcpStream::connect(("127.0.0.1", server.port())).unwrap();
    wait_for("the idle connection", || server.stats().clients == 1);
    for k in 0..500 {
        server.publish(&report(0, k)).unwrap();
    }
    idle.set_read_timeout(Some(Duration::from_millis(300))).unwrap();
    let mut got = Vec::new();
    let mut chunk = [0u8; 65536];
    while let Ok(n) = idle.read(&mut chunk) {
        if n == 0 {
            break;
        }
        got.extend_from_slice(&chunk[..n]);
    }
    assert_eq!(got.len(), wire::COOKIE_LEN, "only our cookie before the peer's: got {} bytes", got.len());
    // After its cookie it is served as any client.
    let mut c = TestClient::tcp_mode(server.port());
    publish_until_received(&server, &mut [&mut c], &report(0, 1000));
}

/// Many idle connections are bounded (connection and handshake caps) and cannot lock a real
/// client out: the oldest handshaking ones are closed to make room.
#[test]
fn idle_connections_are_bounded_and_cannot_lock_out_clients() {
    let (server, _log) = server_with_log(VrpnConfig::default());
    let idle: Vec<TcpStream> = (0..300).map(|_| TcpStream::connect(("127.0.0.1", server.port())).unwrap()).collect();
    std::thread::sleep(Duration::from_millis(300));
    let d = VrpnConfig::default();
    assert!(server.stats().clients <= d.max_handshakes, "{} connections held for 300 idle peers", server.stats().clients);
    let mut c = TestClient::tcp_mode(server.port());
    publish_until_received(&server, &mut [&mut c], &report(0, 7));
    drop(idle);
}

/// A burst of real clients (connecting at once, each answering our cookie with its own) is
/// served: the accept loop lets each new connection send our cookie before accepting the next,
/// so the handshake cap closes connections that had time to answer, not the burst. (Clients
/// that answer only after [`VrpnConfig::max_handshakes`] later connections arrived can still be
/// closed: a synchronised burst of 100 loses 0-3 of them, on threads as on tokio; accepting all
/// of a burst at once lost 75.)
#[test]
fn a_burst_of_clients_connecting_at_once_is_served() {
    let (server, _log) = server_with_log(VrpnConfig::default());
    let n = 100;
    let go = std::sync::Arc::new(std::sync::Barrier::new(n));
    let port = server.port();
    let clients: Vec<_> = (0..n)
        .map(|_| {
            let go = go.clone();
            std::thread::spawn(move || {
                go.wait();
                let Ok(mut s) = TcpStream::connect(("127.0.0.1", port)) else { return };
                let mut cookie = [0u8; wire::COOKIE_LEN];
                if s.read_exact(&mut cookie).is_err() || s.write_all(&cookie).is_err() {
                    return;
                }
                let mut buf = [0u8; 4096];
                while matches!(s.read(&mut buf), Ok(k) if k > 0) {}
            })
        })
        .collect();
    let served = |s: &VrpnServer| s.clients().iter().filter(|c| c.handshaken).count();
    let deadline = Instant::now() + Duration::from_secs(20);
    while served(&server) < 3 * n / 4 {
        assert!(Instant::now() < deadline, "{} of {n} clients of a burst served: {:?}", served(&server), server.stats());
        std::thread::sleep(Duration::from_millis(10));
    }
    server.shutdown();
    for c in clients {
        c.join().unwrap();
    }
}

/// The UDP call-back is no reflector: a datagram naming another host gets no connection there.
#[test]
fn udp_call_back_goes_only_to_the_requesting_address() {
    let (server, log) = server_with_log(VrpnConfig::default());
    // A listener on another loopback address stands for a third host.
    let victim = TcpListener::bind("127.0.0.2:0").unwrap();
    victim.set_nonblocking(true).unwrap();
    let vport = victim.local_addr().unwrap().port();
    let udp = UdpSocket::bind("127.0.0.1:0").unwrap();
    for _ in 0..5 {
        udp.send_to(&wire::encode_connection_request(Ipv4Addr::new(127, 0, 0, 2), vport), ("127.0.0.1", server.port())).unwrap();
    }
    let deadline = Instant::now() + Duration::from_millis(1500);
    while Instant::now() < deadline {
        assert!(victim.accept().is_err(), "the server connected to a host the datagram named");
        std::thread::sleep(Duration::from_millis(10));
    }
    let lines = log.lock().unwrap().clone();
    assert!(lines.iter().any(|l| l.contains("another host")), "{lines:?}");
    assert!(lines.len() <= 2, "coalesced: {lines:?}");
}

/// A flood of call-back requests aimed at closed ports: rate-limited, and a handful of log
/// lines, not one per datagram.
#[test]
fn udp_requests_are_rate_limited_and_logged_coalesced() {
    let (server, log) = server_with_log(VrpnConfig::default());
    let udp = UdpSocket::bind("127.0.0.1:0").unwrap();
    // Closed ports: bound and dropped listeners.
    let ports: Vec<u16> = (0..500).map(|_| TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()).collect();
    for p in &ports {
        udp.send_to(&wire::encode_connection_request(Ipv4Addr::LOCALHOST, *p), ("127.0.0.1", server.port())).unwrap();
    }
    std::thread::sleep(Duration::from_millis(1500));
    let lines = log.lock().unwrap().clone();
    assert!(lines.len() <= 4, "{} log lines for 500 datagrams: {:?}", lines.len(), &lines[..lines.len().min(5)]);
    assert!(server.stats().clients == 0);
}
