//! [`Wgsl`], the recording scalar: evaluating a plant on it builds the expression graph (one node
//! per distinct operation, hash-consed in a thread-local arena), and [`emit`] writes a graph's
//! reachable nodes as WGSL `let`s in evaluation order.

use core::cell::RefCell;
use core::ops::{Add, BitAnd, BitOr, Div, Mul, Neg, Not, Sub};
use std::collections::HashMap;
use std::fmt::Write as _;

use mppi_core::plant::{ModelScalar, Query};

/// A WGSL `f32` expression being recorded: an index into this thread's expression arena.
///
/// Only meaningful while [`WgslPlant`](super::WgslPlant) records a plant (the arena is reset for each plant);
/// values kept from one recording and used in another refer to the wrong nodes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Wgsl(pub(super) u32);

/// A WGSL `bool` expression being recorded (a [`Wgsl`] comparison).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct WgslMask(pub(super) u32);

/// One operation. Operands are arena indices, always smaller than the node's own (a node is
/// built after its operands), so the arena is in evaluation order.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub(super) enum Node {
    /// A read: `(*x)[0]`, `v[0]`, `t`, `dt`, `f32(step)`, `params.k`.
    Input(String),
    /// An `f32` constant, by its bits (so `0.0` and `-0.0` stay apart).
    Const(u32),
    /// The `bool` constant `false`.
    False,
    /// A one-argument builtin (`sin`, `cos`, `sqrt`, `abs`, `exp`, `atan`, `tan`).
    Call1(&'static str, u32),
    /// A two-argument builtin (`min`, `max`).
    Call2(&'static str, u32, u32),
    /// `-a`.
    Neg(u32),
    /// `a op b` (`+ - * /` on `f32`, `< >` giving `bool`, `& |` on `bool`).
    Bin(&'static str, u32, u32),
    /// `!a` on `bool`.
    Not(u32),
    /// `if m { a } else { b }`: fields (m, a, b).
    Select(u32, u32, u32),
    /// A call of an environment's query function.
    Query(&'static str, Vec<u32>),
}

impl Node {
    fn operands(&self) -> Vec<u32> {
        match self {
            Node::Input(_) | Node::Const(_) | Node::False => Vec::new(),
            Node::Call1(_, a) | Node::Neg(a) | Node::Not(a) => vec![*a],
            Node::Call2(_, a, b) | Node::Bin(_, a, b) => vec![*a, *b],
            Node::Select(m, a, b) => vec![*m, *a, *b],
            Node::Query(_, args) => args.clone(),
        }
    }
}

#[derive(Default)]
pub(super) struct Arena {
    pub(super) nodes: Vec<Node>,
    ids: HashMap<Node, u32>,
    /// The first reason the recording cannot become WGSL (a non-finite constant, ...).
    pub(super) error: Option<String>,
}

impl Arena {
    fn fail(&mut self, why: String) {
        self.error.get_or_insert(why);
    }

    fn intern(&mut self, node: Node) -> u32 {
        if let Some(&id) = self.ids.get(&node) {
            return id;
        }
        let Ok(id) = u32::try_from(self.nodes.len()) else {
            self.fail("the plant's expression has more than 2^32 nodes".into());
            return u32::MAX;
        };
        self.nodes.push(node.clone());
        self.ids.insert(node, id);
        id
    }
}

thread_local! {
    static ARENA: RefCell<Arena> = RefCell::new(Arena::default());
}

/// Adds `node` to this thread's arena (or finds its twin). Returns an out-of-range index, which
/// the generator refuses, if the arena is unavailable (it is only borrowed inside this module,
/// never across a call into the plant, so that does not happen).
pub(super) fn intern(node: Node) -> u32 {
    ARENA
        .try_with(|a| match a.try_borrow_mut() {
            Ok(mut a) => a.intern(node),
            Err(_) => u32::MAX,
        })
        .unwrap_or(u32::MAX)
}

pub(super) fn fail(why: String) {
    let _ = ARENA.try_with(|a| {
        if let Ok(mut a) = a.try_borrow_mut() {
            a.fail(why);
        }
    });
}

/// Runs `f` on a fresh arena and returns its result with the arena it recorded.
pub(super) fn record<R>(f: impl FnOnce() -> R) -> Result<(R, Arena), String> {
    let reset = || {
        ARENA
            .try_with(|a| {
                a.try_borrow_mut()
                    .map(|mut a| core::mem::take(&mut *a))
                    .ok()
            })
            .ok()
            .flatten()
            .ok_or_else(|| String::from("the WGSL recording arena is in use"))
    };
    reset()?;
    let r = f();
    Ok((r, reset()?))
}

impl Wgsl {
    pub(super) fn input(expr: String) -> Self {
        Wgsl(intern(Node::Input(expr)))
    }
}

macro_rules! binary {
    ($tr:ident, $f:ident, $op:literal) => {
        impl $tr for Wgsl {
            type Output = Wgsl;
            fn $f(self, rhs: Wgsl) -> Wgsl {
                Wgsl(intern(Node::Bin($op, self.0, rhs.0)))
            }
        }
    };
}
binary!(Add, add, "+");
binary!(Sub, sub, "-");
binary!(Mul, mul, "*");
binary!(Div, div, "/");

impl Neg for Wgsl {
    type Output = Wgsl;
    fn neg(self) -> Wgsl {
        Wgsl(intern(Node::Neg(self.0)))
    }
}

impl BitAnd for WgslMask {
    type Output = WgslMask;
    fn bitand(self, rhs: WgslMask) -> WgslMask {
        // `&` rather than `&&`: both sides are evaluated anyway (they are `let`s).
        WgslMask(intern(Node::Bin("&", self.0, rhs.0)))
    }
}

impl BitOr for WgslMask {
    type Output = WgslMask;
    fn bitor(self, rhs: WgslMask) -> WgslMask {
        WgslMask(intern(Node::Bin("|", self.0, rhs.0)))
    }
}

impl Not for WgslMask {
    type Output = WgslMask;
    fn not(self) -> WgslMask {
        WgslMask(intern(Node::Not(self.0)))
    }
}

// `mul_add` and `clamp_to` keep the trait's defaults (`a * b + c`; `max` then `min`): that is
// what the reference engine computes on `f32`/`f64` (two roundings), and WGSL's `fma` is not
// guaranteed to be fused on every device anyway.
impl ModelScalar for Wgsl {
    type Mask = WgslMask;

    /// Rounds `v` to the nearest `f32`; a value that is not a finite `f32` (NaN, infinite, or
    /// beyond `f32::MAX`) marks the recording as failed (WGSL has no such literals).
    fn constant(v: f64) -> Self {
        let f = v as f32;
        if !f.is_finite() {
            fail(format!("the constant {v:e} is not a finite f32"));
        }
        Wgsl(intern(Node::Const(f.to_bits())))
    }
    fn sincos(self) -> (Self, Self) {
        (
            Wgsl(intern(Node::Call1("sin", self.0))),
            Wgsl(intern(Node::Call1("cos", self.0))),
        )
    }
    fn sqrt(self) -> Self {
        Wgsl(intern(Node::Call1("sqrt", self.0)))
    }
    fn abs(self) -> Self {
        Wgsl(intern(Node::Call1("abs", self.0)))
    }
    fn min(self, other: Self) -> Self {
        Wgsl(intern(Node::Call2("min", self.0, other.0)))
    }
    fn max(self, other: Self) -> Self {
        Wgsl(intern(Node::Call2("max", self.0, other.0)))
    }
    fn exp(self) -> Self {
        Wgsl(intern(Node::Call1("exp", self.0)))
    }
    fn atan(self) -> Self {
        Wgsl(intern(Node::Call1("atan", self.0)))
    }
    fn tan(self) -> Self {
        Wgsl(intern(Node::Call1("tan", self.0)))
    }
    fn lt(self, other: Self) -> WgslMask {
        WgslMask(intern(Node::Bin("<", self.0, other.0)))
    }
    fn gt(self, other: Self) -> WgslMask {
        WgslMask(intern(Node::Bin(">", self.0, other.0)))
    }
    fn never() -> WgslMask {
        WgslMask(intern(Node::False))
    }
    fn select(mask: WgslMask, a: Self, b: Self) -> Self {
        Wgsl(intern(Node::Select(mask.0, a.0, b.0)))
    }
    /// A call of the query's WGSL function (which the environment's WGSL defines).
    fn query<E: Query<N>, const N: usize>(_env: &E, args: [Self; N]) -> Self {
        Wgsl(intern(Node::Query(
            E::WGSL_NAME,
            args.map(|a| a.0).to_vec(),
        )))
    }
}

/// `v` as a WGSL `f32` literal that parses back to exactly `v`: Rust's shortest round-trip
/// digits (always with a `.` or an exponent) and the `f` suffix, so the compiler rounds the
/// decimal once, to `f32` (an unsuffixed literal is an abstract float, rounded to `f64`
/// first). Negative values are parenthesised (`a - -1.0` would read as a decrement).
pub(super) fn literal(v: f32) -> Option<String> {
    if !v.is_finite() {
        return None;
    }
    let mut s = format!("{:?}", v.abs());
    if !s.contains(['.', 'e']) {
        s.push_str(".0");
    }
    Some(if v.is_sign_negative() {
        format!("(-{s}f)")
    } else {
        format!("{s}f")
    })
}

/// Writes the nodes reachable from `outputs` as `let eN = ...;` lines of `body` (constants are
/// written in place) and returns the outputs' WGSL expressions.
pub(super) fn emit(
    nodes: &[Node],
    outputs: &[u32],
    body: &mut String,
) -> Result<Vec<String>, String> {
    let range = |id: u32| format!("expression node {id} is out of range (a broken recording)");
    let mut live = vec![false; nodes.len()];
    for &o in outputs {
        *live.get_mut(o as usize).ok_or_else(|| range(o))? = true;
    }
    for id in (0..nodes.len()).rev() {
        if live.get(id).copied().unwrap_or(false) {
            for op in nodes.get(id).map(Node::operands).unwrap_or_default() {
                if op as usize >= id {
                    return Err(range(op));
                }
                if let Some(l) = live.get_mut(op as usize) {
                    *l = true;
                }
            }
        }
    }
    let mut names: Vec<Option<String>> = vec![None; nodes.len()];
    let mut count = 0usize;
    for (id, node) in nodes.iter().enumerate() {
        if !live.get(id).copied().unwrap_or(false) {
            continue;
        }
        let name = |op: &u32| -> Result<&str, String> {
            names
                .get(*op as usize)
                .and_then(|n| n.as_deref())
                .ok_or_else(|| range(*op))
        };
        let expr = match node {
            Node::Const(bits) => {
                let v = f32::from_bits(*bits);
                let lit = literal(v).ok_or_else(|| format!("the constant {v} is not finite"))?;
                if let Some(n) = names.get_mut(id) {
                    *n = Some(lit);
                }
                continue;
            }
            Node::False => {
                if let Some(n) = names.get_mut(id) {
                    *n = Some("false".into());
                }
                continue;
            }
            Node::Input(s) => s.clone(),
            Node::Call1(f, a) => format!("{f}({})", name(a)?),
            Node::Call2(f, a, b) => format!("{f}({}, {})", name(a)?, name(b)?),
            Node::Neg(a) => format!("-{}", name(a)?),
            Node::Bin(op, a, b) => format!("{} {op} {}", name(a)?, name(b)?),
            Node::Not(a) => format!("!{}", name(a)?),
            // WGSL's `select(f, t, cond)`.
            Node::Select(m, a, b) => format!("select({}, {}, {})", name(b)?, name(a)?, name(m)?),
            Node::Query(f, args) => {
                let args: Result<Vec<&str>, String> = args.iter().map(name).collect();
                format!("{f}({})", args?.join(", "))
            }
        };
        let var = format!("e{count}");
        count += 1;
        let _ = writeln!(body, "    let {var} = {expr};");
        if let Some(n) = names.get_mut(id) {
            *n = Some(var);
        }
    }
    outputs
        .iter()
        .map(|&o| {
            names
                .get(o as usize)
                .cloned()
                .flatten()
                .ok_or_else(|| range(o))
        })
        .collect()
}
