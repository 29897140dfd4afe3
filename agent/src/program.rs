//! Formulas compiled together for the loop: one straight-line program over registers, with every
//! subexpression the formulas share computed once.
//!
//! The plant evaluates 2·N·n formulas at every stage (its unmodeled terms g_i and disturbances
//! d_i, eq15) and each player its n gradient formulas ∂f_i/∂x_i (eq8/eq11). A [`Program`]
//! compiles such a set once, merging identical subtrees (hash-consing), so `sin(2*t)` used by
//! two coordinates is one instruction. Instructions that depend only on one *slow* input (the
//! time t, for the plant) and on constants form a section of their own, skipped while that
//! input keeps its value: the disturbances are evaluated once per stage time for all players
//! (RK4 evaluates its two middle stages at the same t).
//!
//! Every instruction performs exactly the floating-point operation of the corresponding node of
//! the tree, on the same operands, so a program's results equal [`Tape::eval`](crate::expr::Tape)
//! and [`Expr::eval`] bit for bit (tests below). Evaluation allocates nothing: the register file
//! is a [`Registers`] the caller owns.

use std::collections::HashMap;

use crate::expr::{pow, Expr, Func};

/// One instruction: `dst = op(operands)`, registers by index.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Instr {
    Neg {
        dst: u32,
        a: u32,
    },
    Add {
        dst: u32,
        a: u32,
        b: u32,
    },
    Sub {
        dst: u32,
        a: u32,
        b: u32,
    },
    Mul {
        dst: u32,
        a: u32,
        b: u32,
    },
    Div {
        dst: u32,
        a: u32,
        b: u32,
    },
    /// a^b with b not a small integer constant ([`pow`]).
    Pow {
        dst: u32,
        a: u32,
        b: u32,
    },
    /// a^2 = a·a (what `powi(a, 2)` computes, bit for bit).
    Square {
        dst: u32,
        a: u32,
    },
    /// a^k for an integer constant |k| ≤ 64.
    Powi {
        dst: u32,
        a: u32,
        k: i32,
    },
    Call {
        dst: u32,
        a: u32,
        f: Func,
    },
}

impl Instr {
    fn registers(&self) -> [u32; 3] {
        match *self {
            Instr::Neg { dst, a }
            | Instr::Square { dst, a }
            | Instr::Powi { dst, a, .. }
            | Instr::Call { dst, a, .. } => [dst, a, a],
            Instr::Add { dst, a, b }
            | Instr::Sub { dst, a, b }
            | Instr::Mul { dst, a, b }
            | Instr::Div { dst, a, b }
            | Instr::Pow { dst, a, b } => [dst, a, b],
        }
    }
}

/// A node of the merged graph, as the hash-consing key.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum Key {
    Const(u64),
    Var(usize),
    Unary(u8, u32),
    Binary(u8, u32, u32),
    Powi(u32, i32),
    Call(u8, u32),
}

/// Several formulas compiled into one program. See the module documentation.
#[derive(Debug, Clone, PartialEq)]
pub struct Program {
    /// The register file before the first evaluation: the constants in place, zeros elsewhere.
    init: Vec<f64>,
    /// Instructions that depend only on the slow input and constants, then the others.
    slow: Vec<Instr>,
    fast: Vec<Instr>,
    /// (register, variable): the variables the formulas use, loaded before the instructions
    /// (the slow input with the slow section).
    slow_loads: Vec<(u32, u32)>,
    fast_loads: Vec<(u32, u32)>,
    /// The register of each output, in the order of the formulas.
    outputs: Vec<u32>,
    slow_input: Option<usize>,
    /// The smallest length of `vars` the program may read.
    vars_needed: usize,
}

/// The register file of one evaluator of a [`Program`], and what its slow section was last
/// computed for.
#[derive(Debug, Clone)]
pub struct Registers {
    regs: Vec<f64>,
    /// The bits of the slow input the slow section holds values for.
    slow_for: Option<u64>,
}

/// A [`Program`] being compiled: the program so far (without its outputs, set at the end), and
/// what compiling it needs besides.
struct Builder {
    program: Program,
    /// Whether each register depends on a fast input.
    is_fast: Vec<bool>,
    seen: HashMap<Key, u32>,
}

impl Builder {
    fn register(&mut self, key: Key, fast: bool, make: impl FnOnce(u32) -> Option<Instr>, value: f64) -> u32 {
        if let Some(&r) = self.seen.get(&key) {
            return r;
        }
        let r = self.program.init.len() as u32;
        self.program.init.push(value);
        self.is_fast.push(fast);
        if let Some(instr) = make(r) {
            if fast {
                self.program.fast.push(instr);
            } else {
                self.program.slow.push(instr);
            }
        }
        self.seen.insert(key, r);
        r
    }

    fn node(&mut self, e: &Expr) -> u32 {
        match e {
            Expr::Const(c) => self.register(Key::Const(c.to_bits()), false, |_| None, *c),
            Expr::Var(v) => {
                self.program.vars_needed = self.program.vars_needed.max(v + 1);
                let fast = self.program.slow_input != Some(*v);
                if let Some(&r) = self.seen.get(&Key::Var(*v)) {
                    return r;
                }
                let r = self.register(Key::Var(*v), fast, |_| None, 0.0);
                if fast { &mut self.program.fast_loads } else { &mut self.program.slow_loads }.push((r, *v as u32));
                r
            }
            Expr::Neg(a) => {
                let a = self.node(a);
                self.register(Key::Unary(0, a), self.is_fast[a as usize], |dst| Some(Instr::Neg { dst, a }), 0.0)
            }
            Expr::Call(f, a) => {
                let (f, a) = (*f, self.node(a));
                self.register(
                    Key::Call(f as u8, a),
                    self.is_fast[a as usize],
                    |dst| Some(Instr::Call { dst, a, f }),
                    0.0,
                )
            }
            // The tape's rule (expr::Expr::emit): a small integer constant exponent is powi.
            Expr::Pow(a, b) if matches!(**b, Expr::Const(c) if c == c.trunc() && c.abs() <= 64.0) => {
                let Expr::Const(c) = **b else { unreachable!() };
                let (a, k) = (self.node(a), c as i32);
                let fast = self.is_fast[a as usize];
                if k == 2 {
                    self.register(Key::Unary(1, a), fast, |dst| Some(Instr::Square { dst, a }), 0.0)
                } else {
                    self.register(Key::Powi(a, k), fast, |dst| Some(Instr::Powi { dst, a, k }), 0.0)
                }
            }
            Expr::Add(a, b) | Expr::Sub(a, b) | Expr::Mul(a, b) | Expr::Div(a, b) | Expr::Pow(a, b) => {
                let (a, b) = (self.node(a), self.node(b));
                let fast = self.is_fast[a as usize] || self.is_fast[b as usize];
                let (code, make): (u8, fn(u32, u32, u32) -> Instr) = match e {
                    Expr::Add(..) => (0, |dst, a, b| Instr::Add { dst, a, b }),
                    Expr::Sub(..) => (1, |dst, a, b| Instr::Sub { dst, a, b }),
                    Expr::Mul(..) => (2, |dst, a, b| Instr::Mul { dst, a, b }),
                    Expr::Div(..) => (3, |dst, a, b| Instr::Div { dst, a, b }),
                    _ => (4, |dst, a, b| Instr::Pow { dst, a, b }),
                };
                self.register(Key::Binary(code, a, b), fast, |dst| Some(make(dst, a, b)), 0.0)
            }
        }
    }
}

impl Program {
    /// Compiles `formulas` together. `slow_input`, if given, is the variable whose value changes
    /// least often (t for the plant): what depends only on it is recomputed only when it changes.
    pub fn compile(formulas: &[&Expr], slow_input: Option<usize>) -> Program {
        let program = Program {
            init: Vec::new(),
            slow: Vec::new(),
            fast: Vec::new(),
            slow_loads: Vec::new(),
            fast_loads: Vec::new(),
            outputs: Vec::new(),
            slow_input,
            vars_needed: 0,
        };
        let mut b = Builder { program, is_fast: Vec::new(), seen: HashMap::new() };
        let outputs = formulas.iter().map(|f| b.node(f)).collect();
        let p = Program { outputs, ..b.program };
        // What `run`'s unchecked indexing relies on, checked once.
        assert!(p.valid(), "program refers to a register it did not allocate");
        p
    }

    /// The number of outputs (one per formula).
    pub fn outputs(&self) -> usize {
        self.outputs.len()
    }

    /// The number of instructions (slow and fast sections).
    pub fn len(&self) -> usize {
        self.slow.len() + self.fast.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// A register file for evaluating this program.
    pub fn registers(&self) -> Registers {
        Registers { regs: self.init.clone(), slow_for: None }
    }

    /// Evaluates every formula at `vars` into `out` (one value per formula).
    ///
    /// Panics if `regs` was not made by this program, if `vars` is shorter than the variables the
    /// formulas use, or if `out` is shorter than [`Program::outputs`].
    #[inline]
    pub fn eval(&self, vars: &[f64], regs: &mut Registers, out: &mut [f64]) {
        self.eval_patched(vars, 0, &[], regs, out);
    }

    /// [`Program::eval`] at `vars` with `vars[at..at + patch.len()]` replaced by `patch`, without
    /// copying `vars` (a player evaluates its gradient at its estimates y_i with y_ii := x_i; the
    /// plant its terms at x with t appended). The patch may extend past the end of `vars`.
    #[inline]
    pub fn eval_patched(&self, vars: &[f64], at: usize, patch: &[f64], regs: &mut Registers, out: &mut [f64]) {
        assert!(
            regs.regs.len() == self.init.len()
                && vars.len().max(at.saturating_add(patch.len())) >= self.vars_needed
                && out.len() >= self.outputs.len(),
            "program evaluated with mismatched buffers"
        );
        let source = Source { vars, at, patch };
        // The slow input's value (the same key when there is none: the section is computed once).
        let key = self.slow_input.map_or(0, |v| source.get(v).to_bits());
        if regs.slow_for != Some(key) {
            run(&self.slow_loads, &self.slow, &source, &mut regs.regs);
            regs.slow_for = Some(key);
        }
        run(&self.fast_loads, &self.fast, &source, &mut regs.regs);
        for (o, &r) in out.iter_mut().zip(&self.outputs) {
            *o = regs.regs[r as usize];
        }
    }

    /// Checks the invariant [`run`] relies on: every register an instruction names exists.
    fn valid(&self) -> bool {
        let n = self.init.len() as u32;
        self.slow.iter().chain(&self.fast).all(|i| i.registers().iter().all(|&r| r < n))
            && self.slow_loads.iter().chain(&self.fast_loads).all(|&(r, v)| r < n && (v as usize) < self.vars_needed)
    }
}

/// The variables a program reads: `vars`, with `vars[at..at + patch.len()]` read from `patch`.
struct Source<'a> {
    vars: &'a [f64],
    at: usize,
    patch: &'a [f64],
}

impl Source<'_> {
    #[inline]
    fn get(&self, v: usize) -> f64 {
        match self.patch.get(v.wrapping_sub(self.at)) {
            Some(&p) => p,
            None => self.vars[v],
        }
    }
}

/// Loads the variables, then runs `code` on `regs`. Callers guarantee (by [`Program::eval`]'s
/// checks and `Program::valid`, asserted by [`Program::compile`]) that every register index is
/// below `regs.len()`.
#[inline]
fn run(loads: &[(u32, u32)], code: &[Instr], vars: &Source, regs: &mut [f64]) {
    for &(dst, var) in loads {
        regs[dst as usize] = vars.get(var as usize);
    }
    // SAFETY: a Program's instructions only name registers it allocated (`Builder::register`
    // numbers them 0..init.len(), and `regs` is a clone of `init`, checked by `Program::eval`).
    unsafe {
        let r = regs.as_mut_ptr();
        let g = |i: u32| *r.add(i as usize);
        for instr in code {
            match *instr {
                Instr::Neg { dst, a } => *r.add(dst as usize) = -g(a),
                Instr::Add { dst, a, b } => *r.add(dst as usize) = g(a) + g(b),
                Instr::Sub { dst, a, b } => *r.add(dst as usize) = g(a) - g(b),
                Instr::Mul { dst, a, b } => *r.add(dst as usize) = g(a) * g(b),
                Instr::Div { dst, a, b } => *r.add(dst as usize) = g(a) / g(b),
                Instr::Pow { dst, a, b } => *r.add(dst as usize) = pow(g(a), g(b)),
                Instr::Square { dst, a } => {
                    let v = g(a);
                    *r.add(dst as usize) = v * v
                }
                Instr::Powi { dst, a, k } => *r.add(dst as usize) = g(a).powi(k),
                Instr::Call { dst, a, f } => *r.add(dst as usize) = f.apply(g(a)),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::expr::parse;

    fn vars_of(name: &str) -> Result<usize, String> {
        match name {
            "x" => Ok(0),
            "y" => Ok(1),
            "t" => Ok(2),
            _ => Err("x, y or t".into()),
        }
    }

    const FORMULAS: &[&str] = &[
        "x^2 + y^2 + x + y + 1 + 10*exp(x) + (x - y)^2",
        "2*sin(2*t)",
        "2*sin(2*t) + x^3 - y^-2",
        "x^2.5 + y^x + tanh(x*y) / (1 + x^2)",
        "sqrt(abs(x)) * sgn(y) - cos(t)^4 + ln(2 + sin(t))",
        "-x^2 + (-y)^3 + tan(x/7)",
        "1/0 + t",
    ];

    /// The program equals the tree and the tape, bit for bit, including NaN and infinities.
    #[test]
    fn equals_the_tape_bit_for_bit() {
        let exprs: Vec<Expr> = FORMULAS.iter().map(|f| parse(f, &vars_of).unwrap()).collect();
        let refs: Vec<&Expr> = exprs.iter().collect();
        for slow in [None, Some(2)] {
            let p = Program::compile(&refs, slow);
            assert!(p.valid());
            let mut regs = p.registers();
            let mut out = vec![0.0; p.outputs()];
            let mut seed = 12345u64;
            let mut next = || {
                seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((seed >> 11) as f64 / (1u64 << 53) as f64) * 8.0 - 4.0
            };
            for _ in 0..500 {
                // t changes only every few evaluations, as at the stages of RK4.
                let v = [next(), next(), (next() * 2.0).round() / 2.0];
                p.eval(&v, &mut regs, &mut out);
                for (k, e) in exprs.iter().enumerate() {
                    let tape = e.compile().eval(&v);
                    assert_eq!(
                        out[k].to_bits(),
                        tape.to_bits(),
                        "formula {} at {v:?}: {} vs tape {}",
                        FORMULAS[k],
                        out[k],
                        tape
                    );
                    assert!(out[k].to_bits() == e.eval(&v).to_bits() || out[k].is_nan());
                }
            }
        }
    }

    #[test]
    fn shared_subexpressions_are_computed_once() {
        let a = parse("2*sin(2*t)", &vars_of).unwrap();
        let b = parse("2*sin(2*t) + x", &vars_of).unwrap();
        let p = Program::compile(&[&a, &a, &b], Some(2));
        // 2*t, sin, 2*sin: slow; x + that: fast; t and x loaded.
        assert_eq!((p.slow.len(), p.fast.len(), p.slow_loads.len(), p.fast_loads.len()), (3, 1, 1, 1));
        let mut regs = p.registers();
        let mut out = [0.0; 3];
        p.eval(&[1.0, 0.0, 0.25], &mut regs, &mut out);
        assert_eq!(out[0], 2.0 * (2.0f64 * 0.25).sin());
        assert_eq!(out[1], out[0]);
        assert_eq!(out[2], out[0] + 1.0);
        // The slow section is kept while t stays: a new x changes only the fast part.
        p.eval(&[3.0, 0.0, 0.25], &mut regs, &mut out);
        assert_eq!(out[2], out[0] + 3.0);
        p.eval(&[3.0, 0.0, 0.5], &mut regs, &mut out);
        assert_eq!(out[0], 2.0 * 1.0f64.sin());
    }

    #[test]
    fn a_patch_replaces_variables() {
        let a = parse("x*10 + y + t", &vars_of).unwrap();
        let p = Program::compile(&[&a], None);
        let mut out = [0.0];
        p.eval_patched(&[1.0, 2.0, 3.0], 1, &[5.0], &mut p.registers(), &mut out);
        assert_eq!(out[0], 10.0 + 5.0 + 3.0);
        p.eval_patched(&[1.0, 2.0, 3.0], 0, &[7.0, 8.0], &mut p.registers(), &mut out);
        assert_eq!(out[0], 70.0 + 8.0 + 3.0);
    }

    #[test]
    #[should_panic(expected = "mismatched buffers")]
    fn short_vars_are_refused() {
        let a = parse("x + y", &vars_of).unwrap();
        let p = Program::compile(&[&a], None);
        p.eval(&[1.0], &mut p.registers(), &mut [0.0]);
    }
}
