//! Unit tests of the link layer and the messages: standard check values, the COBS reference
//! vectors, round trips, and random bytes fed to the decoders (which must never panic).

use proptest::prelude::*;

use super::frame::*;
use super::message::*;
use hiball_models::ceiling::LedAddress;

#[test]
fn crc32c_standard_check_values() {
    // The CRC catalogue's check value for CRC-32/ISCSI.
    assert_eq!(crc32c(b"123456789"), 0xE306_9283);
    // RFC 3720 (iSCSI) §B.4 test vectors.
    assert_eq!(crc32c(&[0u8; 32]), 0x8A91_36AA);
    assert_eq!(crc32c(&[0xFFu8; 32]), 0x62A8_AB43);
    let inc: Vec<u8> = (0u8..32).collect();
    assert_eq!(crc32c(&inc), 0x46DD_794E);
    let dec: Vec<u8> = (0u8..32).rev().collect();
    assert_eq!(crc32c(&dec), 0x113F_DB5C);
    assert_eq!(crc32c(b""), 0);
}

fn enc(input: &[u8]) -> Vec<u8> {
    let mut out = vec![0u8; input.len() + input.len() / 254 + 1];
    let n = cobs_encode(input, &mut out).expect("buffer sized");
    out.truncate(n);
    out.push(0);
    out
}

#[test]
fn cobs_reference_vectors() {
    // Cheshire & Baker 1999; the examples tabulated on Wikipedia's COBS page.
    assert_eq!(enc(&[0x00]), [0x01, 0x01, 0x00]);
    assert_eq!(enc(&[0x00, 0x00]), [0x01, 0x01, 0x01, 0x00]);
    assert_eq!(enc(&[0x00, 0x11, 0x00]), [0x01, 0x02, 0x11, 0x01, 0x00]);
    assert_eq!(enc(&[0x11, 0x22, 0x00, 0x33]), [0x03, 0x11, 0x22, 0x02, 0x33, 0x00]);
    assert_eq!(enc(&[0x11, 0x22, 0x33, 0x44]), [0x05, 0x11, 0x22, 0x33, 0x44, 0x00]);
    assert_eq!(enc(&[0x11, 0x00, 0x00, 0x00]), [0x02, 0x11, 0x01, 0x01, 0x01, 0x00]);
    let a: Vec<u8> = (0x01..=0xFE).collect(); // 254 non-zero bytes
    let mut want = vec![0xFF];
    want.extend(&a);
    want.push(0);
    assert_eq!(enc(&a), want);
    let b: Vec<u8> = (0x00..=0xFE).collect();
    let mut want = vec![0x01, 0xFF];
    want.extend(1..=0xFEu8);
    want.push(0);
    assert_eq!(enc(&b), want);
    let c: Vec<u8> = (0x01..=0xFF).collect();
    let mut want = vec![0xFF];
    want.extend(1..=0xFEu8);
    want.extend([0x02, 0xFF, 0x00]);
    assert_eq!(enc(&c), want);
    let mut d: Vec<u8> = (0x02..=0xFF).collect();
    d.push(0);
    let mut want = vec![0xFF];
    want.extend(2..=0xFFu8);
    want.extend([0x01, 0x01, 0x00]);
    assert_eq!(enc(&d), want);
    let mut e: Vec<u8> = (0x03..=0xFF).collect();
    e.extend([0x00, 0x01]);
    let mut want = vec![0xFE];
    want.extend(3..=0xFFu8);
    want.extend([0x02, 0x01, 0x00]);
    assert_eq!(enc(&e), want);
}

#[test]
fn cobs_decode_refuses_broken_structure() {
    let mut out = [0u8; MAX_FRAME];
    assert_eq!(cobs_decode(&[0x05, 0x11], &mut out), Err(FrameError::Cobs)); // code past the end
    assert_eq!(cobs_decode(&[0x03, 0x11, 0x00], &mut out), Err(FrameError::Cobs)); // zero inside
}

fn sample_packets() -> Vec<Packet<'static>> {
    let address = LedAddress { port: 3, panel_code: 41, led: 31 };
    vec![
        Packet { seq: 7, msg: Message::Hello(Hello { min_version: 1, max_version: 1, window: 16, first_seq: 0xFFFF_FFF0 }) },
        Packet { seq: 0xFFFF_FFFF, msg: Message::Measure(MeasureCmd { tether: 1, unit: 1, lepd: 5, address, integrations: 8, current_a: 1.2345678901234567 }) },
        Packet { seq: 9, msg: Message::Wait { dt_s: 3.3e-4 } },
        Packet { seq: 10, msg: Message::Ping },
        Packet {
            seq: 7,
            msg: Message::Caps(Caps { version: 1, ports: 4, tethers: 2, units_per_tether: 2, balls: 3, window: 16, max_integrations: 64, num_leds: 3008, now_s: 12.5 }),
        },
        Packet {
            seq: 11,
            msg: Message::Sample(Sample {
                tether: 0,
                unit: 1,
                lepd: 2,
                address,
                integrations: 4,
                t_s: 0.1,
                duration_s: 3.3e-4,
                now_s: 0.1003,
                counts: [[1, -2, 3, i32::MAX], [i32::MIN, 0, 65535, 7], [9, 10, 11, 12]],
            }),
        },
        Packet { seq: 12, msg: Message::Ack { now_s: 1.0 } },
        Packet { seq: 13, msg: Message::Pong { now_s: 2.0, counters: DeviceCounters { rx_frames: 1, rx_crc_errors: 2, rx_malformed: 3, rx_out_of_order: 4, rx_duplicates: 5 } } },
        Packet { seq: 14, msg: Message::Nak { reason: NakReason::Gap } },
        Packet { seq: 15, msg: Message::Error { code: ErrorCode::Limit, text: "LED limit: LED 12 flashed again too soon — ±µs" } },
    ]
}

#[test]
fn every_message_round_trips_through_the_wire() {
    let mut dec = FrameDecoder::new();
    for p in sample_packets() {
        let mut wire = [0u8; MAX_WIRE];
        let n = p.encode(&mut wire);
        assert!(n > 0 && wire[n - 1] == 0);
        assert!(!wire[..n - 1].contains(&0), "COBS leaves no zero inside a frame");
        let mut got = None;
        for &b in &wire[..n] {
            if let Feed::Frame(payload) = dec.push(b) {
                let owned = payload.to_vec();
                got = Some(owned);
            }
        }
        let payload = got.expect("a frame");
        assert_eq!(Packet::parse(&payload).expect("parses"), p);
    }
}

#[test]
fn body_layouts_have_the_documented_lengths() {
    // docs/cib-protocol.md §4: HELLO 7, MEASURE 17, WAIT 8, PING 0, CAPS 20, SAMPLE 81, ACK 8,
    // PONG 28, NAK 1 bytes of body after the 6-byte header.
    let want = [7, 17, 8, 0, 20, 81, 8, 28, 1];
    for (p, w) in sample_packets().iter().zip(want) {
        let mut buf = [0u8; MAX_FRAME - 4];
        assert_eq!(p.encode_payload(&mut buf), HEADER_LEN + w, "{:?}", p.msg);
    }
}

#[test]
fn a_measure_frame_byte_by_byte() {
    // The worked example of docs/cib-protocol.md §5.
    let p = Packet {
        seq: 0x0000_0102,
        msg: Message::Measure(MeasureCmd { tether: 1, unit: 0, lepd: 3, address: LedAddress { port: 2, panel_code: 0x0105, led: 17 }, integrations: 4, current_a: 1.5 }),
    };
    let mut buf = [0u8; MAX_FRAME - 4];
    let n = p.encode_payload(&mut buf);
    assert_eq!(
        &buf[..n],
        &[0x01, 0x02, 0x02, 0x01, 0x00, 0x00, 0x01, 0x00, 0x03, 0x02, 0x05, 0x01, 0x11, 0x04, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xF8, 0x3F]
    );
    let crc = crc32c(&buf[..n]);
    let mut wire = [0u8; MAX_WIRE];
    let w = p.encode(&mut wire);
    let mut plain = buf[..n].to_vec();
    plain.extend(crc.to_le_bytes());
    assert_eq!(&wire[..w], &enc(&plain)[..]);
    assert_eq!(crc, 0x64CC_43BF, "CRC of the worked example (printed in the document)");
    assert_eq!(&wire[..w], &[0x05, 0x01, 0x02, 0x02, 0x01, 0x01, 0x02, 0x01, 0x07, 0x03, 0x02, 0x05, 0x01, 0x11, 0x04, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x07, 0xF8, 0x3F, 0xBF, 0x43, 0xCC, 0x64, 0x00]);
}

#[test]
fn corruption_truncation_and_garbage_are_refused_and_resynchronised() {
    let p = sample_packets()[5];
    let mut wire = [0u8; MAX_WIRE];
    let n = p.encode(&mut wire);
    let mut dec = FrameDecoder::new();
    // One flipped bit (not making a zero): CRC error.
    let mut bad = wire[..n].to_vec();
    bad[20] ^= if bad[20] == 0x10 { 0x01 } else { 0x10 };
    let results: Vec<_> = bad.iter().filter_map(|&b| match dec.push(b) {
        Feed::Pending => None,
        Feed::Frame(_) => Some(Ok(())),
        Feed::Bad(e) => Some(Err(e)),
    }).collect();
    assert!(results.iter().all(|r| r.is_err()), "{results:?}");
    // A truncated frame with its delimiter.
    let mut trunc = wire[..30].to_vec();
    trunc.push(0);
    let bad: Vec<_> = trunc.iter().filter_map(|&b| if let Feed::Bad(e) = dec.push(b) { Some(e) } else { None }).collect();
    assert_eq!(bad.len(), 1);
    // 1000 bytes of garbage without a delimiter, then a good frame: one TooLong, then the frame.
    let mut stream = vec![0x55u8; 1000];
    stream.push(0);
    stream.extend_from_slice(&wire[..n]);
    let mut frames = 0;
    let mut errors = Vec::new();
    for &b in &stream {
        match dec.push(b) {
            Feed::Frame(f) => {
                assert_eq!(Packet::parse(f).expect("parses"), p);
                frames += 1;
            }
            Feed::Bad(e) => errors.push(e),
            Feed::Pending => {}
        }
    }
    assert_eq!((frames, errors), (1, vec![FrameError::TooLong]));
}

#[test]
fn parse_refuses_wrong_version_type_and_length() {
    let mut buf = [0u8; MAX_FRAME - 4];
    let n = sample_packets()[2].encode_payload(&mut buf);
    let mut v = buf[..n].to_vec();
    v[0] = 2;
    assert_eq!(Packet::parse(&v), Err(ParseError::Version(2)));
    let mut t = buf[..n].to_vec();
    t[1] = 0x7F;
    assert_eq!(Packet::parse(&t), Err(ParseError::UnknownType(0x7F)));
    assert!(matches!(Packet::parse(&buf[..n - 1]), Err(ParseError::Length { kind: 0x03, len: 7 })));
    assert!(Packet::parse(&buf[..3]).is_err());
}

#[test]
fn tether_mapping_is_a_bijection_on_four_balls() {
    for ball in 0..4u8 {
        let (t, u) = tether_of(ball);
        assert!(t < 2 && u < 2);
        assert_eq!(ball_of(t, u), ball);
    }
    assert_eq!(tether_of(1), (1, 0), "two HiBalls use both tethers");
}

proptest! {
    #[test]
    fn cobs_round_trips_any_bytes(data in proptest::collection::vec(any::<u8>(), 0..600)) {
        let e = enc(&data);
        prop_assert!(!e[..e.len() - 1].contains(&0));
        prop_assert!(e.len() - 1 <= data.len() + data.len() / 254 + 1);
        let mut out = vec![0u8; data.len() + 1];
        let n = cobs_decode(&e[..e.len() - 1], &mut out).expect("decodes");
        prop_assert_eq!(&out[..n], &data[..]);
    }

    #[test]
    fn random_bytes_never_panic_the_decoders(data in proptest::collection::vec(any::<u8>(), 0..2000)) {
        let mut dec = FrameDecoder::new();
        for &b in &data {
            if let Feed::Frame(f) = dec.push(b) {
                let _ = Packet::parse(f);
            }
        }
        let mut out = [0u8; MAX_FRAME];
        let _ = cobs_decode(&data[..data.len().min(MAX_ENCODED)], &mut out);
        let _ = Packet::parse(&data[..data.len().min(MAX_FRAME)]);
    }

    #[test]
    fn any_single_bit_flip_is_detected(seq in any::<u32>(), which in 0usize..10, bit in 0usize..8, at in 0usize..1000) {
        let mut p = sample_packets()[which];
        p.seq = seq;
        let mut wire = [0u8; MAX_WIRE];
        let n = p.encode(&mut wire);
        let mut bad = wire[..n].to_vec();
        let i = at % (n - 1);
        bad[i] ^= 1 << bit;
        let mut dec = FrameDecoder::new();
        for &b in &bad {
            if let Feed::Frame(f) = dec.push(b) {
                prop_assert!(false, "a frame with a flipped bit was accepted: {:?}", Packet::parse(f));
            }
        }
    }

    #[test]
    fn valid_frames_survive_surrounding_garbage(junk in proptest::collection::vec(any::<u8>(), 0..300), which in 0usize..10) {
        let p = sample_packets()[which];
        let mut wire = [0u8; MAX_WIRE];
        let n = p.encode(&mut wire);
        let mut stream = junk.clone();
        stream.push(0); // the sender's flush delimiter ends whatever junk came before
        stream.extend_from_slice(&wire[..n]);
        let mut dec = FrameDecoder::new();
        let mut last = None;
        for &b in &stream {
            if let Feed::Frame(f) = dec.push(b) {
                last = Some(f.to_vec());
            }
        }
        let last = last.expect("the frame");
        prop_assert_eq!(Packet::parse(&last).ok(), Some(p));
    }
}
