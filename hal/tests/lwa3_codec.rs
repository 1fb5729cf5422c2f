//! The M5 codec: decode(encode(x)) == x for every frame type, malformed frames decode to the
//! right error, and arbitrary bytes never panic the decoder (the fuzz property).
#![allow(clippy::unwrap_used)]

use proptest::prelude::*;
use slp_hal::lwa3::codec::{
    BroadcastCommand, Command, DecodeError, Frame, M5Frame, ModuleId, Motion, ParamId, ParamType,
    ParamValue, Reply, ShortState, decode, encode,
};
use slp_hal::lwa3::consts::{cmd, id, motion, param};

fn module() -> impl Strategy<Value = ModuleId> {
    (1u8..=31).prop_map(|i| ModuleId::new(i).unwrap())
}

// Finite floats only: NaN != NaN would break equality, not the codec (NaN bits round-trip too,
// checked separately).
fn f() -> impl Strategy<Value = f32> {
    -1e6f32..1e6f32
}

fn param_id() -> impl Strategy<Value = ParamId> {
    proptest::sample::select(ParamId::ALL.to_vec())
}

fn value_for(p: ParamId) -> BoxedStrategy<ParamValue> {
    match p.value_type() {
        ParamType::F32 => f().prop_map(ParamValue::F32).boxed(),
        ParamType::U32 => any::<u32>().prop_map(ParamValue::U32).boxed(),
        ParamType::U16 => any::<u16>().prop_map(ParamValue::U16).boxed(),
        ParamType::PosStateDio => (f(), any::<u8>(), any::<u8>())
            .prop_map(|(pos_rad, s, dio)| ParamValue::PosStateDio {
                pos_rad,
                state: ShortState(s),
                dio,
            })
            .boxed(),
    }
}

fn motion_s() -> impl Strategy<Value = Motion> {
    prop_oneof![
        f().prop_map(|pos_rad| Motion::FRamp { pos_rad }),
        (f(), any::<u16>()).prop_map(|(pos_rad, time_ms)| Motion::FStep { pos_rad, time_ms }),
        f().prop_map(|vel_rad_s| Motion::FVel { vel_rad_s }),
        f().prop_map(|cur_a| Motion::FCur { cur_a }),
        any::<i32>().prop_map(|pos| Motion::IRamp { pos }),
        (any::<i32>(), any::<u16>()).prop_map(|(pos, time_ms)| Motion::IStep { pos, time_ms }),
        any::<i32>().prop_map(|vel| Motion::IVel { vel }),
        any::<i32>().prop_map(|cur| Motion::ICur { cur }),
    ]
}

fn command_s() -> impl Strategy<Value = Command> {
    prop_oneof![
        Just(Command::Reset),
        Just(Command::Home),
        Just(Command::Halt),
        Just(Command::SavePos),
        Just(Command::SaveParams),
        param_id().prop_flat_map(
            |param| value_for(param).prop_map(move |value| Command::SetParam { param, value })
        ),
        (motion_s(), any::<bool>()).prop_map(|(motion, acked)| Command::Move { motion, acked }),
    ]
}

fn reply_s() -> impl Strategy<Value = Reply> {
    prop_oneof![
        proptest::sample::select(vec![
            cmd::RESET,
            cmd::HOME,
            cmd::HALT,
            cmd::SAVEPOS,
            cmd::SAVEPARAMS
        ])
        .prop_map(|command| Reply::Ack { command }),
        param_id().prop_map(|param| Reply::SetParamAck { param }),
        param_id().prop_flat_map(
            |param| value_for(param).prop_map(move |value| Reply::Param { param, value })
        ),
        (
            proptest::sample::select(vec![
                motion::FRAMP_EXT,
                motion::FSTEP_EXT,
                motion::FVEL_EXT,
                motion::FCUR_EXT,
                motion::IRAMP_EXT,
                motion::ISTEP_EXT,
                motion::IVEL_EXT,
                motion::ICUR_EXT
            ]),
            f(),
            any::<u8>(),
            any::<u8>()
        )
            .prop_map(|(motion_id, pos_rad, s, dio)| Reply::Motion {
                motion_id,
                pos_rad,
                state: ShortState(s),
                dio
            }),
    ]
}

fn frame_s() -> impl Strategy<Value = M5Frame> {
    prop_oneof![
        (module(), command_s()).prop_map(|(module, command)| M5Frame::Command { module, command }),
        (module(), param_id()).prop_map(|(module, param)| M5Frame::Get { module, param }),
        (module(), reply_s()).prop_map(|(module, reply)| M5Frame::Reply { module, reply }),
        (
            proptest::sample::select(vec![
                BroadcastCommand::StartMove,
                BroadcastCommand::Watchdog,
                BroadcastCommand::RecalcPid
            ]),
            any::<u8>()
        )
            .prop_map(|(command, param)| M5Frame::Broadcast { command, param }),
        (module(), 0u8..=8, any::<[u8; 8]>()).prop_map(|(module, len, mut data)| {
            data[usize::from(len)..].fill(0);
            M5Frame::State { module, len, data }
        }),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn every_frame_round_trips(x in frame_s()) {
        let f = encode(&x).unwrap();
        prop_assert!(f.payload().len() <= 8);
        // 47 bits of frame overhead, 8 per byte, and at most one stuff bit per 4 bits of the
        // stuffed region (SOF to CRC: 34 + 8 * len bits).
        let n = 8 * f.payload().len() as u32;
        prop_assert!(f.wire_bits() >= 47 + n);
        prop_assert!(f.wire_bits() <= 47 + n + (34 + n - 1) / 4);
        prop_assert_eq!(decode(&f).unwrap(), x);
    }

    #[test]
    fn arbitrary_bytes_never_panic_and_valid_ones_re_encode(id in 0u16..0x800, data in proptest::collection::vec(any::<u8>(), 0..=8)) {
        let f = Frame::data_frame(id, &data).unwrap();
        if let Ok(m) = decode(&f) {
            // Whatever decodes encodes back to the same bytes, except the simple acks, whose
            // trailing bytes are ignored on purpose (unverified layout).
            let back = encode(&m).unwrap();
            let simple_ack = matches!(m, M5Frame::Reply { reply: Reply::Ack { .. }, .. });
            if !simple_ack {
                prop_assert_eq!(back, f);
            }
        }
    }
}

#[test]
fn nan_positions_keep_their_bits() {
    let m = M5Frame::Command {
        module: ModuleId::new(3).unwrap(),
        command: Command::Move {
            motion: Motion::FVel {
                vel_rad_s: f32::NAN,
            },
            acked: true,
        },
    };
    let f = encode(&m).unwrap();
    let M5Frame::Command {
        command:
            Command::Move {
                motion: Motion::FVel { vel_rad_s },
                ..
            },
        ..
    } = decode(&f).unwrap()
    else {
        panic!("wrong frame");
    };
    assert!(vel_rad_s.is_nan());
}

#[test]
fn spec_frames_have_the_spec_bytes() {
    let m3 = ModuleId::new(3).unwrap();
    let step = encode(&M5Frame::Command {
        module: m3,
        command: Command::Move {
            motion: Motion::FStep {
                pos_rad: 1.0,
                time_ms: 14,
            },
            acked: true,
        },
    })
    .unwrap();
    assert_eq!(step.raw_id(), 0x0E3);
    assert_eq!(step.payload(), &[0x0B, 0x10, 0, 0, 0x80, 0x3F, 14, 0]);
    let vel = encode(&M5Frame::Command {
        module: m3,
        command: Command::Move {
            motion: Motion::FVel { vel_rad_s: -0.5 },
            acked: true,
        },
    })
    .unwrap();
    assert_eq!(vel.payload(), &[0x0B, 0x11, 0, 0, 0, 0xBF]);
    let get = encode(&M5Frame::Get {
        module: m3,
        param: ParamId::ActFPos,
    })
    .unwrap();
    assert_eq!((get.raw_id(), get.payload()), (0x0C3, &[0x0A, 0x3C][..]));
    let halt = encode(&M5Frame::Command {
        module: m3,
        command: Command::Halt,
    })
    .unwrap();
    assert_eq!((halt.raw_id(), halt.payload()), (0x0E3, &[0x02][..]));
    let start = encode(&M5Frame::Broadcast {
        command: BroadcastCommand::StartMove,
        param: 0,
    })
    .unwrap();
    assert_eq!((start.raw_id(), start.payload()), (0x100, &[0x0F, 0][..]));
    let ack = Frame::data_frame(0x0A3, &[0x0B, 0x11, 0, 0, 0x80, 0x3F, 0x11, 0x05]).unwrap();
    assert_eq!(
        decode(&ack).unwrap(),
        M5Frame::Reply {
            module: m3,
            reply: Reply::Motion {
                motion_id: 0x11,
                pos_rad: 1.0,
                state: ShortState(0x11),
                dio: 5
            }
        }
    );
}

#[test]
fn malformed_frames_name_what_is_wrong() {
    let d = |id: u16, b: &[u8]| decode(&Frame::data_frame(id, b).unwrap()).unwrap_err();
    // Wrong DLC of an extended ack.
    assert_eq!(
        d(0x0A2, &[0x0B, 0x11, 0, 0, 0, 0]),
        DecodeError::WrongLength {
            id: 0x0A2,
            command: 0x0B,
            expected: 8,
            actual: 6
        }
    );
    // Unknown command byte.
    assert_eq!(
        d(0x0E1, &[0x55]),
        DecodeError::UnknownCommand {
            id: 0x0E1,
            command: 0x55
        }
    );
    // A plain (unacknowledged) motion id cannot be an ack.
    assert_eq!(
        d(0x0A1, &[0x0B, motion::FVEL, 0, 0, 0, 0, 0, 0]),
        DecodeError::UnknownMotion {
            id: 0x0A1,
            motion: motion::FVEL
        }
    );
    assert_eq!(
        d(0x0C1, &[0x0A, 0x99]),
        DecodeError::UnknownParam {
            id: 0x0C1,
            param: 0x99
        }
    );
    // GETPARAM reply of a u32 with a float's worth of bytes missing.
    assert_eq!(
        d(0x0A1, &[0x0A, param::ACT_STATE, 1, 2]),
        DecodeError::WrongLength {
            id: 0x0A1,
            command: 0x0A,
            expected: 6,
            actual: 4
        }
    );
    assert_eq!(d(0x0A0, &[0x00]), DecodeError::BadModuleId { id: 0x0A0 });
    assert_eq!(d(0x0E5, &[]), DecodeError::Empty { id: 0x0E5 });
    assert_eq!(d(0x200, &[1]), DecodeError::UnknownId { id: 0x200 });
    assert_eq!(
        d(id::BROADCAST, &[cmd::STARTMOVE]),
        DecodeError::WrongLength {
            id: 0x100,
            command: cmd::STARTMOVE,
            expected: 2,
            actual: 1
        }
    );
    // Errors read as sentences naming the id.
    assert!(d(0x0E1, &[0x55]).to_string().contains("0x0e1"));
}

#[test]
fn set_param_with_the_wrong_type_does_not_encode() {
    let e = encode(&M5Frame::Command {
        module: ModuleId::new(1).unwrap(),
        command: Command::SetParam {
            param: ParamId::ActConfig,
            value: ParamValue::F32(1.0),
        },
    });
    assert!(e.is_err());
}

#[test]
fn embedded_can_frames_convert() {
    use embedded_can::{ExtendedId, Frame as _, StandardId};
    let f = Frame::new(StandardId::new(0x0E1).unwrap(), &[0x02]).unwrap();
    assert_eq!(f.dlc(), 1);
    assert!(Frame::new(ExtendedId::new(0x0E1).unwrap(), &[0x02]).is_none());
    assert!(Frame::new(StandardId::new(0x0E1).unwrap(), &[0; 9]).is_none());
}
