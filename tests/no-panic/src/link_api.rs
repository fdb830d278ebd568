//! The link's public entry points, for the `f32` protocol.

use mppi_core::link::{
    self, CostChunk, Fnv64, Key, MAX_FRAME, MAX_PLAN, Message, Receiver, Refusal, RefusalCode,
    Request, ResponseMode, TopN,
};
use mppi_core::{Mppi, MppiParams, Weighting};

use crate::{byte, input, show, sink};

/// Every public entry point of the link for an `f32` controller of `NU` inputs and horizon
/// `N`: encoders, decoders (keyed and not), the receiver on opaque bytes, `select_top` and the
/// configuration hash.
pub(crate) fn link_api<const NU: usize, const N: usize>() {
    let mut params = MppiParams::<f32, NU>::isotropic(input(0), input(1), input(2), 16, input(3));
    params.weighting = Weighting::Total;
    let ctrl = match Mppi::<f32, 4, NU, N>::new(params) {
        Ok(c) => c,
        Err(e) => return show(e),
    };
    let key = Key::new([byte(0); link::KEY_LEN]);
    let mut frame = [0u8; MAX_FRAME];
    let mut plan = [0.0f32; MAX_PLAN + 16];
    let plan_len = ctrl.plan().write_flat(&mut plan);
    let x = [input(0); 4];
    let mode = if input(2) > 0.5 {
        ResponseMode::AllCosts
    } else {
        ResponseMode::TopN(u16::from(byte(3)))
    };
    let mut msgs = [Message::Refused(Refusal {
        plan_version: 1,
        code: RefusalCode::Replay,
        detail: 2,
    }); 4];
    let plan = plan.get(..plan_len).unwrap_or(&[]);
    match Request::new(1, 2, byte(4).into(), mode, input(5), &x, plan) {
        Ok(mut r) => {
            r.config_hash = link::config_hash(ctrl.config(), Fnv64::new().f32(input(6)).finish());
            sink(r.state().first().copied().unwrap_or(0.0) + r.plan().len() as f32);
            msgs[0] = Message::Request(r);
        }
        Err(e) => show(e),
    }
    let costs = [input(7); 16];
    if let Ok(c) = CostChunk::new(1, byte(5).into(), byte(6).into(), 0, &costs) {
        msgs[1] = Message::Costs(c);
    }
    let mut pairs = [(0u32, 0.0f32); 4];
    let sel = link::select_top(&costs, input(8), &mut pairs);
    let top = TopN::new(
        1,
        byte(7).into(),
        sel.non_finite,
        sel.dropped_mass,
        sel.min_cost,
        pairs.get(..sel.count).unwrap_or(&[]),
    );
    if let Ok(t) = top {
        msgs[2] = Message::Top(t);
    }
    let mut rx = Receiver::new();
    let mut keyed = Receiver::keyed(key);
    for (i, m) in msgs.iter().enumerate() {
        let n = if i % 2 == 0 {
            link::encode(3, i as u32, m, &mut frame)
        } else {
            link::encode_keyed(3, i as u32, m, &key, &mut frame)
        };
        match n {
            Ok(n) => {
                sink(m.encoded_len() as f32 + m.encoded_len_tagged() as f32);
                let bytes = frame.get(..n).unwrap_or(&[]);
                if let Ok((f, used)) = link::decode(bytes) {
                    sink(f.seq as f32 + used as f32);
                }
                if let Err(e) = link::decode_keyed(bytes, &key) {
                    show(e);
                }
            }
            Err(e) => show(e),
        }
    }
    for i in 0..2 * MAX_FRAME {
        let b = if i < 4 * 64 {
            frame.get(i).copied().unwrap_or(0)
        } else {
            byte(i)
        };
        rx.push(b);
        keyed.push(b);
        for r in [&mut rx, &mut keyed] {
            while let Some(ev) = r.poll() {
                match ev {
                    Ok(f) => sink(f.session as f32),
                    Err(e) => {
                        show(e);
                        sink(e.frame_len().unwrap_or(0) as f32);
                    }
                }
            }
        }
    }
    if let Some(e) = rx.abandon_partial() {
        show(e);
    }
    sink((rx.skipped() + rx.bad_headers() + keyed.pending() as u32) as f32);
    keyed.clear();
    sink(link::crc32(&frame) as f32);
}
