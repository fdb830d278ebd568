//! Serving one byte stream, with optional fault injection.

use std::io::{self, Read, Write};
use std::time::Duration;

use mppi_core::Sampler;
use mppi_core::link::{self, Receiver};

use super::{OffloadError, OffloadServer};

/// Faults to inject into the answers (all off by default). "Every n-th" counts requests from 1.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Faults {
    /// Flip a payload byte of the first frame of every n-th answer (0: never): a bad CRC.
    pub corrupt_every: u32,
    /// Before every n-th answer, resend the previous answer (0: never): a stale response.
    pub stale_every: u32,
    /// Delay every n-th answer by `delay` (0: never): a late response.
    pub delay_every: u32,
    /// The delay of a late answer.
    pub delay: Duration,
    /// Stop serving after this many requests (0: never): a host that dies.
    pub exit_after: u64,
}

/// What a [`OffloadServer::serve`] session did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ServeSummary {
    /// Requests answered.
    pub requests: u64,
    /// Frames from the controller dropped as corrupt (or not requests).
    pub bad_frames: u64,
    /// Requests refused with a refusal frame (size, shape, configuration, parameters, replay).
    pub refused: u64,
}

impl<S, const NX: usize, const NU: usize, const N: usize> OffloadServer<S, NX, NU, N>
where
    S: Sampler<f32, NX, NU, N>,
    S::Error: std::error::Error + Send + Sync + 'static,
{
    /// Serves one connection until it closes (or `faults.exit_after` requests were answered):
    /// reads requests, writes answers and refusals, with the configured faults.
    pub fn serve<L: Read + Write>(&mut self, mut stream: L) -> Result<ServeSummary, OffloadError> {
        let mut rx = match self.key {
            Some(k) => Receiver::keyed(k),
            None => Receiver::new(),
        };
        let mut summary = ServeSummary::default();
        let mut bytes = [0u8; 4096];
        loop {
            let n = match stream.read(&mut bytes) {
                Ok(0) => return Ok(summary),
                Ok(n) => n,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(e.into()),
            };
            for &b in bytes.get(..n).unwrap_or(&[]) {
                rx.push(b);
                while let Some(ev) = rx.poll() {
                    let before = self.answered;
                    let Some(out) = self.respond(ev.copied(), &mut summary) else {
                        continue;
                    };
                    if self.answered > before {
                        self.send_with_faults(&mut stream, out)?;
                    } else {
                        stream.write_all(&out)?;
                        stream.flush()?;
                    }
                    if self.faults.exit_after != 0 && self.answered >= self.faults.exit_after {
                        return Ok(summary);
                    }
                }
            }
        }
    }

    fn send_with_faults<L: Write>(&mut self, stream: &mut L, mut out: Vec<u8>) -> io::Result<()> {
        let n = self.answered;
        let every = |e: u32| e != 0 && n.is_multiple_of(u64::from(e));
        if every(self.faults.stale_every) && !self.previous.is_empty() {
            stream.write_all(&self.previous)?;
        }
        let clean = out.clone();
        if every(self.faults.corrupt_every) {
            // A payload byte of the first frame: its CRC no longer matches.
            if let Some(b) = out.get_mut(link::HEADER_LEN + 3) {
                *b ^= 0x40;
            }
        }
        if every(self.faults.delay_every) {
            std::thread::sleep(self.faults.delay);
        }
        stream.write_all(&out)?;
        stream.flush()?;
        self.previous = clean;
        Ok(())
    }
}
