//! CAN frames come from the wire: any id and payload must decode to a frame or a `DecodeError`
//! whose message renders, never a panic; whatever decodes re-encodes to the same bytes (except
//! the simple acks, whose trailing bytes are ignored by design); and the emulated modules and
//! the wire-time computation accept any frame.
#![no_main]

use libfuzzer_sys::fuzz_target;
use slp_hal::lwa3::codec::{Frame, M5Frame, Reply, decode, encode};
use slp_hal::lwa3::{Emulator, EmulatorConfig};
use slp_hal::{JointLimits, JointVec};

fuzz_target!(|data: &[u8]| {
    if data.len() < 2 {
        return;
    }
    let id = u16::from_le_bytes([data[0], data[1]]) & 0x7FF;
    let payload = &data[2..data.len().min(10)];
    let Some(frame) = Frame::data_frame(id, payload) else {
        return;
    };
    let bits = frame.wire_bits();
    assert!((47..=160).contains(&bits), "{bits}");
    match decode(&frame) {
        Ok(m) => {
            let back = encode(&m).expect("a decoded frame encodes");
            if !matches!(
                m,
                M5Frame::Reply {
                    reply: Reply::Ack { .. },
                    ..
                }
            ) {
                assert_eq!(back, frame);
            }
        }
        Err(e) => {
            let _ = e.to_string();
        }
    }
    let limits = JointLimits {
        pos_min_rad: JointVec::repeat(-1.0),
        pos_max_rad: JointVec::repeat(1.0),
        vel_max_rad_s: JointVec::repeat(2.0),
        effort_max_nm: JointVec::repeat(1.0),
    };
    let mut emu = Emulator::new(EmulatorConfig::lwa3(&limits, &JointVec::zeros()), 0);
    emu.handle(1_000, &frame, &mut |_, r| {
        assert!(
            decode(r).is_ok(),
            "the emulator replied with a malformed frame"
        );
    });
    emu.advance_to(10_000_000);
});
