//! Sweep resume over randomly damaged results CSVs: a valid CSV of a small grid, then byte
//! edits, line repeats, swaps and truncation. Asserts: no panic; every kept row is the row of
//! its point (hash, rollouts, nu, seed) and round-trips through the CSV; every point is either
//! kept or run, once; every non-empty line of the file is kept or set aside (none lost).
#![no_main]

use arbitrary::Arbitrary;
use libfuzzer_sys::fuzz_target;
use mppi_sim::experiment::resume::{HEADER, Point, Row, plan};

#[derive(Arbitrary, Debug)]
enum Damage {
    Flip { at: u16, byte: u8 },
    Insert { at: u16, byte: u8 },
    Delete { at: u16 },
    RepeatLine { line: u8 },
    SwapLines { a: u8, b: u8 },
    Truncate { at: u16 },
}

#[derive(Arbitrary, Debug)]
struct Input {
    points: u8,
    written: u8,
    damage: Vec<Damage>,
}

fn point(i: usize) -> Point {
    Point {
        rollouts: 10 + i % 3,
        nu: [1.0, 1000.0, 0.5][i % 3] * (1 + i / 3) as f64,
        seed: (i / 2) as u64,
        hash: format!(
            "{:016x}",
            0x1234_5678_9abc_def0_u64.wrapping_mul(i as u64 + 1)
        ),
    }
}

fn row(p: &Point) -> Row {
    Row {
        rollouts: p.rollouts,
        nu: p.nu,
        seed: p.seed,
        mean_cost: 12.5 * p.nu,
        total_cost: 250.0,
        time_to_goal: f64::NAN,
        success: false,
        crashed: p.seed % 2 == 1,
        mean_compute_ms: 0.25,
        hash: p.hash.clone(),
    }
}

fuzz_target!(|input: Input| {
    let n = 1 + usize::from(input.points % 12);
    let points: Vec<Point> = (0..n).map(point).collect();
    let mut bytes = format!("{HEADER}\n").into_bytes();
    for p in points.iter().take(usize::from(input.written)) {
        bytes.extend_from_slice(row(p).to_csv().as_bytes());
        bytes.push(b'\n');
    }
    for d in input.damage.iter().take(16) {
        let at = |i: u16| usize::from(i) % (bytes.len() + 1);
        match *d {
            Damage::Flip { at: i, byte } => {
                let i = at(i);
                if let Some(b) = bytes.get_mut(i) {
                    *b = byte;
                }
            }
            Damage::Insert { at: i, byte } => bytes.insert(at(i), byte),
            Damage::Delete { at: i } => {
                let i = at(i);
                if i < bytes.len() {
                    bytes.remove(i);
                }
            }
            Damage::Truncate { at: i } => bytes.truncate(at(i)),
            Damage::RepeatLine { line } | Damage::SwapLines { a: line, .. } => {
                let mut lines: Vec<Vec<u8>> =
                    bytes.split(|&b| b == b'\n').map(<[u8]>::to_vec).collect();
                let i = usize::from(line) % lines.len();
                if let Damage::SwapLines { b, .. } = *d {
                    let j = usize::from(b) % lines.len();
                    lines.swap(i, j);
                } else {
                    let l = lines[i].clone();
                    lines.insert(i, l);
                }
                bytes = lines.join(&b'\n');
            }
        }
    }
    let text = String::from_utf8_lossy(&bytes).into_owned();
    let r = plan(Some(&text), &points);

    assert_eq!(r.done.len(), n);
    for (i, kept) in r.done.iter().enumerate() {
        if let Some(row) = kept {
            let p = &points[i];
            assert_eq!(row.hash, p.hash);
            assert_eq!(
                (row.rollouts, row.nu.to_bits(), row.seed),
                (p.rollouts, p.nu.to_bits(), p.seed)
            );
            let back = Row::parse(&row.to_csv()).expect("a kept row re-parses");
            assert_eq!(back.hash, row.hash);
            assert!(!r.todo.contains(&i), "point {i} both kept and run");
        } else {
            assert!(r.todo.contains(&i), "point {i} neither kept nor run");
        }
    }
    assert!(
        r.todo.windows(2).all(|w| w[0] < w[1]),
        "todo not once each, in order"
    );
    // Blank lines carry nothing; every other line is the header, kept or set aside.
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let header_ok = lines.next().is_some_and(|h| h.trim_end() == HEADER);
    let body = lines.count();
    let kept = r.done.iter().flatten().count();
    assert!(
        r.aside.iter().all(|(_, l)| !l.trim().is_empty()),
        "a blank line set aside"
    );
    if header_ok {
        assert_eq!(kept + r.aside.len(), body, "a line was lost");
    } else {
        assert_eq!(kept, 0);
        assert_eq!(
            r.aside.len(),
            body + usize::from(!text.trim().is_empty()),
            "a line was lost"
        );
    }
});
