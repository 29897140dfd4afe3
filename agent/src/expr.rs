//! The formula language of scenario files: parse a formula, differentiate it exactly
//! (symbolically), and compile it to a flat tape that evaluates without allocation.
//!
//! Costs f_i need exact first derivatives (the control law, eq8/eq11) and exact second
//! derivatives (the Jacobian of the pseudo-gradient for the equilibrium solver), so a formula is
//! kept as a tree ([`Expr`]) that [`Expr::derivative`] differentiates, and every tree that is
//! evaluated in the loop is compiled once into a [`Tape`].
//!
//! Grammar (usual precedence, `^` binds tightest and is right-associative, unary minus binds
//! looser than `^`, so `-x^2 = -(x^2)`):
//! `expr := term (('+'|'-') term)*`, `term := unary (('*'|'/') unary)*`,
//! `unary := '-' unary | power`, `power := atom ('^' unary)?`,
//! `atom := number | name | name '(' expr ')' | '(' expr ')'`.
//! Functions: `sin cos tan exp ln log sqrt tanh abs sgn`; constants `pi`, `e`.
//! `abs` and `sgn` are not smooth: they may appear in plant formulas, not in costs.

use std::fmt;

/// A function of one argument.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Func {
    Sin,
    Cos,
    Tan,
    Exp,
    Ln,
    Sqrt,
    Tanh,
    Abs,
    Sgn,
}

impl Func {
    fn from_name(name: &str) -> Option<Func> {
        Some(match name {
            "sin" => Func::Sin,
            "cos" => Func::Cos,
            "tan" => Func::Tan,
            "exp" => Func::Exp,
            "ln" | "log" => Func::Ln,
            "sqrt" => Func::Sqrt,
            "tanh" => Func::Tanh,
            "abs" => Func::Abs,
            "sgn" | "sign" => Func::Sgn,
            _ => return None,
        })
    }

    fn name(self) -> &'static str {
        match self {
            Func::Sin => "sin",
            Func::Cos => "cos",
            Func::Tan => "tan",
            Func::Exp => "exp",
            Func::Ln => "ln",
            Func::Sqrt => "sqrt",
            Func::Tanh => "tanh",
            Func::Abs => "abs",
            Func::Sgn => "sgn",
        }
    }

    #[inline]
    pub(crate) fn apply(self, a: f64) -> f64 {
        match self {
            Func::Sin => a.sin(),
            Func::Cos => a.cos(),
            Func::Tan => a.tan(),
            Func::Exp => a.exp(),
            Func::Ln => a.ln(),
            Func::Sqrt => a.sqrt(),
            Func::Tanh => a.tanh(),
            Func::Abs => a.abs(),
            Func::Sgn => sgn(a),
        }
    }
}

/// The signum function with sgn(0) = 0 (the convention of the RISE observer, eq12), and
/// sgn(NaN) = 0. Without branches: the RISE observer's error changes sign at almost every step
/// once it has converged, which no branch predictor follows.
#[inline]
pub fn sgn(a: f64) -> f64 {
    ((a > 0.0) as i8 - (a < 0.0) as i8) as f64
}

/// A formula as a tree. Variables are indices into the evaluation slice.
#[derive(Debug, Clone, PartialEq)]
pub enum Expr {
    Const(f64),
    Var(usize),
    Neg(Box<Expr>),
    Add(Box<Expr>, Box<Expr>),
    Sub(Box<Expr>, Box<Expr>),
    Mul(Box<Expr>, Box<Expr>),
    Div(Box<Expr>, Box<Expr>),
    Pow(Box<Expr>, Box<Expr>),
    Call(Func, Box<Expr>),
}

/// What is wrong with a formula. Positions are 1-based character columns.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExprError {
    #[error("column {column}: {message}")]
    Syntax { column: usize, message: String },
    #[error("column {column}: unknown variable `{name}` ({hint})")]
    UnknownVariable { column: usize, name: String, hint: String },
    #[error("column {column}: unknown function `{name}` (known: sin cos tan exp ln sqrt tanh abs sgn)")]
    UnknownFunction { column: usize, name: String },
    #[error("`{0}` is not differentiable; a cost must be twice continuously differentiable (Assumption 1)")]
    NotSmooth(&'static str),
    #[error("its derivatives grow beyond {MAX_DERIVATIVE_NODES} operations (the second derivative of a long product grows as its length cubed); write it more compactly, for example with powers")]
    TooLarge,
}

/// The bound on the size of a derivative, in nodes, checked before it is built: it bounds the time
/// and memory of differentiating a cost twice (a node takes about 40 bytes; the bound
/// over-estimates, so real derivatives stay well below it).
pub const MAX_DERIVATIVE_NODES: usize = 20_000_000;

// ---------------------------------------------------------------------------------------------
// Simplifying constructors: they keep derivatives small (0 and 1 are folded away), which keeps
// the compiled tapes short.

// `(Some(x), _) if x == 0.0` says what is compared (a float equal to zero, either sign); a float
// literal pattern would hide it.
#[allow(clippy::redundant_guards)]
impl Expr {
    pub fn c(v: f64) -> Expr {
        Expr::Const(v)
    }

    pub fn var(i: usize) -> Expr {
        Expr::Var(i)
    }

    fn as_const(&self) -> Option<f64> {
        match self {
            Expr::Const(v) => Some(*v),
            _ => None,
        }
    }

    #[allow(clippy::should_implement_trait)]
    pub fn neg(a: Expr) -> Expr {
        match a {
            Expr::Const(v) => Expr::Const(-v),
            Expr::Neg(inner) => *inner,
            a => Expr::Neg(Box::new(a)),
        }
    }

    #[allow(clippy::should_implement_trait)]
    pub fn add(a: Expr, b: Expr) -> Expr {
        match (a.as_const(), b.as_const()) {
            (Some(x), Some(y)) => Expr::Const(x + y),
            (Some(x), _) if x == 0.0 => b,
            (_, Some(y)) if y == 0.0 => a,
            _ => match b {
                Expr::Neg(nb) => Expr::Sub(Box::new(a), nb),
                b => Expr::Add(Box::new(a), Box::new(b)),
            },
        }
    }

    #[allow(clippy::should_implement_trait)]
    pub fn sub(a: Expr, b: Expr) -> Expr {
        match (a.as_const(), b.as_const()) {
            (Some(x), Some(y)) => Expr::Const(x - y),
            (Some(x), _) if x == 0.0 => Expr::neg(b),
            (_, Some(y)) if y == 0.0 => a,
            _ => Expr::Sub(Box::new(a), Box::new(b)),
        }
    }

    #[allow(clippy::should_implement_trait)]
    pub fn mul(a: Expr, b: Expr) -> Expr {
        match (a.as_const(), b.as_const()) {
            (Some(x), Some(y)) => Expr::Const(x * y),
            (Some(x), _) if x == 0.0 => Expr::Const(0.0),
            (_, Some(y)) if y == 0.0 => Expr::Const(0.0),
            (Some(x), _) if x == 1.0 => b,
            (_, Some(y)) if y == 1.0 => a,
            (Some(x), _) if x == -1.0 => Expr::neg(b),
            (_, Some(y)) if y == -1.0 => Expr::neg(a),
            _ => Expr::Mul(Box::new(a), Box::new(b)),
        }
    }

    #[allow(clippy::should_implement_trait)]
    pub fn div(a: Expr, b: Expr) -> Expr {
        match (a.as_const(), b.as_const()) {
            (Some(x), Some(y)) if y != 0.0 => Expr::Const(x / y),
            (Some(x), _) if x == 0.0 => Expr::Const(0.0),
            (_, Some(y)) if y == 1.0 => a,
            _ => Expr::Div(Box::new(a), Box::new(b)),
        }
    }

    pub fn pow(a: Expr, b: Expr) -> Expr {
        match (a.as_const(), b.as_const()) {
            (Some(x), Some(y)) => Expr::Const(x.powf(y)),
            (_, Some(y)) if y == 0.0 => Expr::Const(1.0),
            (_, Some(y)) if y == 1.0 => a,
            _ => Expr::Pow(Box::new(a), Box::new(b)),
        }
    }

    pub fn call(f: Func, a: Expr) -> Expr {
        match a.as_const() {
            Some(x) => Expr::Const(f.apply(x)),
            None => Expr::Call(f, Box::new(a)),
        }
    }

    /// Does the formula use variable `v`?
    pub fn uses(&self, v: usize) -> bool {
        match self {
            Expr::Const(_) => false,
            Expr::Var(i) => *i == v,
            Expr::Neg(a) | Expr::Call(_, a) => a.uses(v),
            Expr::Add(a, b) | Expr::Sub(a, b) | Expr::Mul(a, b) | Expr::Div(a, b) | Expr::Pow(a, b) => {
                a.uses(v) || b.uses(v)
            }
        }
    }

    /// The number of nodes of the tree.
    pub fn size(&self) -> usize {
        match self {
            Expr::Const(_) | Expr::Var(_) => 1,
            Expr::Neg(a) | Expr::Call(_, a) => 1 + a.size(),
            Expr::Add(a, b) | Expr::Sub(a, b) | Expr::Mul(a, b) | Expr::Div(a, b) | Expr::Pow(a, b) => {
                1 + a.size() + b.size()
            }
        }
    }

    /// The exact partial derivative with respect to variable `v`, by the rules of calculus.
    /// Fails on `abs` and `sgn` when their argument depends on `v`, and when the derivative would
    /// exceed [`MAX_DERIVATIVE_NODES`].
    pub fn derivative(&self, v: usize) -> Result<Expr, ExprError> {
        // An upper bound of the derivative's size before building it: each rule copies at most
        // the subtrees below it once per level.
        if self.derivative_size_bound(v) > MAX_DERIVATIVE_NODES {
            return Err(ExprError::TooLarge);
        }
        self.derivative_unbounded(v)
    }

    /// An upper bound of the size of the derivative with respect to `v` (saturating).
    fn derivative_size_bound(&self, v: usize) -> usize {
        if !self.uses(v) {
            return 1;
        }
        match self {
            Expr::Const(_) | Expr::Var(_) => 1,
            Expr::Neg(a) => 1 + a.derivative_size_bound(v),
            Expr::Add(a, b) | Expr::Sub(a, b) => {
                1usize.saturating_add(a.derivative_size_bound(v)).saturating_add(b.derivative_size_bound(v))
            }
            Expr::Mul(a, b) | Expr::Div(a, b) | Expr::Pow(a, b) | Expr::Call(_, a @ b) => {
                let (sa, sb) = (a.size(), b.size());
                (8usize)
                    .saturating_add(a.derivative_size_bound(v))
                    .saturating_add(b.derivative_size_bound(v))
                    .saturating_add(3usize.saturating_mul(sa.saturating_add(sb)))
            }
        }
    }

    fn derivative_unbounded(&self, v: usize) -> Result<Expr, ExprError> {
        Ok(match self {
            Expr::Const(_) => Expr::c(0.0),
            Expr::Var(i) => Expr::c(if *i == v { 1.0 } else { 0.0 }),
            Expr::Neg(a) => Expr::neg(a.derivative_unbounded(v)?),
            Expr::Add(a, b) => Expr::add(a.derivative_unbounded(v)?, b.derivative_unbounded(v)?),
            Expr::Sub(a, b) => Expr::sub(a.derivative_unbounded(v)?, b.derivative_unbounded(v)?),
            Expr::Mul(a, b) => Expr::add(
                Expr::mul(a.derivative_unbounded(v)?, (**b).clone()),
                Expr::mul((**a).clone(), b.derivative_unbounded(v)?),
            ),
            Expr::Div(a, b) => {
                // (a/b)' = a'/b - a b'/b^2
                let da = a.derivative_unbounded(v)?;
                let db = b.derivative_unbounded(v)?;
                Expr::sub(
                    Expr::div(da, (**b).clone()),
                    Expr::div(Expr::mul((**a).clone(), db), Expr::pow((**b).clone(), Expr::c(2.0))),
                )
            }
            Expr::Pow(a, b) => {
                if !b.uses(v) {
                    // (a^b)' = b a^(b-1) a'  (b constant in v)
                    let da = a.derivative_unbounded(v)?;
                    Expr::mul(
                        Expr::mul((**b).clone(), Expr::pow((**a).clone(), Expr::sub((**b).clone(), Expr::c(1.0)))),
                        da,
                    )
                } else {
                    // (a^b)' = a^b (b' ln a + b a'/a)
                    let da = a.derivative_unbounded(v)?;
                    let db = b.derivative_unbounded(v)?;
                    Expr::mul(
                        self.clone(),
                        Expr::add(
                            Expr::mul(db, Expr::call(Func::Ln, (**a).clone())),
                            Expr::div(Expr::mul((**b).clone(), da), (**a).clone()),
                        ),
                    )
                }
            }
            Expr::Call(f, a) => {
                if !a.uses(v) {
                    return Ok(Expr::c(0.0));
                }
                let da = a.derivative_unbounded(v)?;
                let inner = (**a).clone();
                let outer = match f {
                    Func::Sin => Expr::call(Func::Cos, inner),
                    Func::Cos => Expr::neg(Expr::call(Func::Sin, inner)),
                    Func::Tan => Expr::add(Expr::c(1.0), Expr::pow(Expr::call(Func::Tan, inner), Expr::c(2.0))),
                    Func::Exp => Expr::call(Func::Exp, inner),
                    Func::Ln => Expr::div(Expr::c(1.0), inner),
                    Func::Sqrt => Expr::div(Expr::c(0.5), Expr::call(Func::Sqrt, inner)),
                    Func::Tanh => Expr::sub(Expr::c(1.0), Expr::pow(Expr::call(Func::Tanh, inner), Expr::c(2.0))),
                    Func::Abs | Func::Sgn => return Err(ExprError::NotSmooth(f.name())),
                };
                Expr::mul(outer, da)
            }
        })
    }

    /// Evaluates the tree directly (slow path; the loop uses [`Tape`]).
    pub fn eval(&self, vars: &[f64]) -> f64 {
        match self {
            Expr::Const(c) => *c,
            Expr::Var(i) => vars[*i],
            Expr::Neg(a) => -a.eval(vars),
            Expr::Add(a, b) => a.eval(vars) + b.eval(vars),
            Expr::Sub(a, b) => a.eval(vars) - b.eval(vars),
            Expr::Mul(a, b) => a.eval(vars) * b.eval(vars),
            Expr::Div(a, b) => a.eval(vars) / b.eval(vars),
            Expr::Pow(a, b) => pow(a.eval(vars), b.eval(vars)),
            Expr::Call(f, a) => f.apply(a.eval(vars)),
        }
    }

    /// Compiles the tree into a tape.
    pub fn compile(&self) -> Tape {
        let mut tape = Tape { ops: Vec::new(), depth: 0 };
        let mut depth = 0usize;
        self.emit(&mut tape.ops, &mut depth, &mut tape.depth);
        tape
    }

    fn emit(&self, ops: &mut Vec<Op>, depth: &mut usize, max: &mut usize) {
        let push = |ops: &mut Vec<Op>, op: Op, depth: &mut usize, max: &mut usize| {
            ops.push(op);
            *depth += 1;
            *max = (*max).max(*depth);
        };
        match self {
            Expr::Const(c) => push(ops, Op::Const(*c), depth, max),
            Expr::Var(i) => push(ops, Op::Var(*i), depth, max),
            Expr::Neg(a) => {
                a.emit(ops, depth, max);
                ops.push(Op::Neg);
            }
            Expr::Call(f, a) => {
                a.emit(ops, depth, max);
                ops.push(Op::Call(*f));
            }
            Expr::Pow(a, b) if matches!(**b, Expr::Const(c) if c == c.trunc() && c.abs() <= 64.0) => {
                a.emit(ops, depth, max);
                let Expr::Const(c) = **b else { unreachable!() };
                ops.push(Op::Powi(c as i32));
            }
            Expr::Add(a, b) | Expr::Sub(a, b) | Expr::Mul(a, b) | Expr::Div(a, b) | Expr::Pow(a, b) => {
                a.emit(ops, depth, max);
                b.emit(ops, depth, max);
                *depth -= 1;
                ops.push(match self {
                    Expr::Add(..) => Op::Add,
                    Expr::Sub(..) => Op::Sub,
                    Expr::Mul(..) => Op::Mul,
                    Expr::Div(..) => Op::Div,
                    _ => Op::Pow,
                });
            }
        }
    }
}

/// a^b as the tape computes it: `powi` for a small integer exponent, `powf` otherwise.
#[inline]
pub(crate) fn pow(a: f64, b: f64) -> f64 {
    if b == b.trunc() && b.abs() <= 64.0 {
        a.powi(b as i32)
    } else {
        a.powf(b)
    }
}

impl fmt::Display for Expr {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Expr::Const(c) => write!(f, "{c}"),
            Expr::Var(i) => write!(f, "v{i}"),
            Expr::Neg(a) => write!(f, "(-{a})"),
            Expr::Add(a, b) => write!(f, "({a} + {b})"),
            Expr::Sub(a, b) => write!(f, "({a} - {b})"),
            Expr::Mul(a, b) => write!(f, "({a} * {b})"),
            Expr::Div(a, b) => write!(f, "({a} / {b})"),
            Expr::Pow(a, b) => write!(f, "({a} ^ {b})"),
            Expr::Call(func, a) => write!(f, "{}({a})", func.name()),
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Tape: postfix code for a small stack machine.

#[derive(Debug, Clone, Copy, PartialEq)]
enum Op {
    Const(f64),
    Var(usize),
    Neg,
    Add,
    Sub,
    Mul,
    Div,
    Pow,
    Powi(i32),
    Call(Func),
}

/// A compiled formula. Evaluation allocates only for formulas deeper than 32 stack slots.
#[derive(Debug, Clone, PartialEq)]
pub struct Tape {
    ops: Vec<Op>,
    depth: usize,
}

impl Tape {
    /// Evaluates the formula at `vars`. The formula must have been resolved against a variable
    /// table no larger than `vars` (the scenario validation guarantees it).
    #[inline]
    pub fn eval(&self, vars: &[f64]) -> f64 {
        if self.depth <= 32 {
            let mut stack = [0.0f64; 32];
            self.run(vars, &mut stack)
        } else {
            let mut stack = vec![0.0f64; self.depth];
            self.run(vars, &mut stack)
        }
    }

    /// Is this tape the constant zero (for example the derivative of a term that does not use a
    /// variable)?
    pub fn is_zero(&self) -> bool {
        matches!(self.ops.as_slice(), [Op::Const(c)] if *c == 0.0)
    }

    #[inline]
    fn run(&self, vars: &[f64], stack: &mut [f64]) -> f64 {
        let mut sp = 0usize;
        for op in &self.ops {
            match *op {
                Op::Const(c) => {
                    stack[sp] = c;
                    sp += 1;
                }
                Op::Var(i) => {
                    stack[sp] = vars[i];
                    sp += 1;
                }
                Op::Neg => stack[sp - 1] = -stack[sp - 1],
                Op::Powi(k) => stack[sp - 1] = stack[sp - 1].powi(k),
                Op::Call(f) => stack[sp - 1] = f.apply(stack[sp - 1]),
                Op::Add | Op::Sub | Op::Mul | Op::Div | Op::Pow => {
                    sp -= 1;
                    let b = stack[sp];
                    let a = stack[sp - 1];
                    stack[sp - 1] = match op {
                        Op::Add => a + b,
                        Op::Sub => a - b,
                        Op::Mul => a * b,
                        Op::Div => a / b,
                        _ => pow(a, b),
                    };
                }
            }
        }
        stack[0]
    }
}

// ---------------------------------------------------------------------------------------------
// Parser

/// Parses `src`, resolving each name with `resolve` (which returns the variable index, or a hint
/// for the error message when the name is unknown).
pub fn parse(src: &str, resolve: &dyn Fn(&str) -> Result<usize, String>) -> Result<Expr, ExprError> {
    let chars: Vec<char> = src.chars().collect();
    // Bounds that keep every recursive walk of the tree (derivatives, compilation) far from the
    // stack's end, whatever the input.
    if chars.len() > MAX_FORMULA_CHARS {
        return Err(ExprError::Syntax {
            column: MAX_FORMULA_CHARS,
            message: format!("formula longer than {MAX_FORMULA_CHARS} characters"),
        });
    }
    let mut p = Parser { chars: &chars, pos: 0, resolve, depth: 0 };
    p.skip_ws();
    if p.pos >= chars.len() {
        return Err(ExprError::Syntax { column: 1, message: "empty formula".into() });
    }
    let e = p.expr()?;
    p.skip_ws();
    if p.pos < chars.len() {
        return Err(p.error(format!("unexpected `{}`", chars[p.pos])));
    }
    Ok(e)
}

/// The longest formula accepted.
pub const MAX_FORMULA_CHARS: usize = 4000;
/// The deepest nesting of parentheses, calls, powers and signs accepted.
pub const MAX_NESTING: usize = 100;

struct Parser<'a> {
    chars: &'a [char],
    pos: usize,
    resolve: &'a dyn Fn(&str) -> Result<usize, String>,
    depth: usize,
}

impl Parser<'_> {
    fn error(&self, message: String) -> ExprError {
        ExprError::Syntax { column: self.pos + 1, message }
    }

    fn skip_ws(&mut self) {
        while self.pos < self.chars.len() && self.chars[self.pos].is_whitespace() {
            self.pos += 1;
        }
    }

    fn peek(&mut self) -> Option<char> {
        self.skip_ws();
        self.chars.get(self.pos).copied()
    }

    fn expr(&mut self) -> Result<Expr, ExprError> {
        let mut e = self.term()?;
        while let Some(c @ ('+' | '-')) = self.peek() {
            self.pos += 1;
            let rhs = self.term()?;
            e = if c == '+' { Expr::add(e, rhs) } else { Expr::sub(e, rhs) };
        }
        Ok(e)
    }

    fn term(&mut self) -> Result<Expr, ExprError> {
        let mut e = self.unary()?;
        while let Some(c @ ('*' | '/')) = self.peek() {
            self.pos += 1;
            let rhs = self.unary()?;
            e = if c == '*' { Expr::mul(e, rhs) } else { Expr::div(e, rhs) };
        }
        Ok(e)
    }

    fn unary(&mut self) -> Result<Expr, ExprError> {
        self.depth += 1;
        if self.depth > MAX_NESTING {
            return Err(self.error(format!("formula nested deeper than {MAX_NESTING} levels")));
        }
        let r = self.unary_inner();
        self.depth -= 1;
        r
    }

    fn unary_inner(&mut self) -> Result<Expr, ExprError> {
        match self.peek() {
            Some('-') => {
                self.pos += 1;
                Ok(Expr::neg(self.unary()?))
            }
            Some('+') => {
                self.pos += 1;
                self.unary()
            }
            _ => self.power(),
        }
    }

    fn power(&mut self) -> Result<Expr, ExprError> {
        let base = self.atom()?;
        if self.peek() == Some('^') {
            self.pos += 1;
            let exp = self.unary()?;
            return Ok(Expr::pow(base, exp));
        }
        Ok(base)
    }

    fn atom(&mut self) -> Result<Expr, ExprError> {
        let Some(c) = self.peek() else {
            return Err(self.error("formula ends where a value was expected".into()));
        };
        let start = self.pos;
        if c.is_ascii_digit() || c == '.' {
            let mut end = self.pos;
            while end < self.chars.len() && (self.chars[end].is_ascii_digit() || self.chars[end] == '.') {
                end += 1;
            }
            if end < self.chars.len() && (self.chars[end] == 'e' || self.chars[end] == 'E') {
                let mut k = end + 1;
                if k < self.chars.len() && (self.chars[k] == '+' || self.chars[k] == '-') {
                    k += 1;
                }
                if k < self.chars.len() && self.chars[k].is_ascii_digit() {
                    while k < self.chars.len() && self.chars[k].is_ascii_digit() {
                        k += 1;
                    }
                    end = k;
                }
            }
            let text: String = self.chars[start..end].iter().collect();
            self.pos = end;
            return text
                .parse::<f64>()
                .map(Expr::c)
                .map_err(|_| ExprError::Syntax { column: start + 1, message: format!("bad number `{text}`") });
        }
        if c.is_alphabetic() || c == '_' {
            let mut end = self.pos;
            while end < self.chars.len() && (self.chars[end].is_alphanumeric() || self.chars[end] == '_') {
                end += 1;
            }
            let name: String = self.chars[start..end].iter().collect();
            self.pos = end;
            if self.peek() == Some('(') {
                let Some(func) = Func::from_name(&name) else {
                    return Err(ExprError::UnknownFunction { column: start + 1, name });
                };
                self.pos += 1;
                let arg = self.expr()?;
                if self.peek() != Some(')') {
                    return Err(self.error(format!("expected `)` to close `{name}(`")));
                }
                self.pos += 1;
                return Ok(Expr::call(func, arg));
            }
            return match name.as_str() {
                "pi" => Ok(Expr::c(std::f64::consts::PI)),
                "e" => Ok(Expr::c(std::f64::consts::E)),
                _ => match (self.resolve)(&name) {
                    Ok(i) => Ok(Expr::var(i)),
                    Err(hint) => Err(ExprError::UnknownVariable { column: start + 1, name, hint }),
                },
            };
        }
        if c == '(' {
            self.pos += 1;
            let e = self.expr()?;
            if self.peek() != Some(')') {
                return Err(self.error("expected `)`".into()));
            }
            self.pos += 1;
            return Ok(e);
        }
        Err(self.error(format!("unexpected `{c}`")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vars(name: &str) -> Result<usize, String> {
        match name {
            "a" => Ok(0),
            "b" => Ok(1),
            "t" => Ok(2),
            _ => Err("known: a, b, t".into()),
        }
    }

    fn p(src: &str) -> Expr {
        parse(src, &vars).unwrap()
    }

    #[test]
    fn precedence_and_associativity() {
        let v = [2.0, 3.0, 0.5];
        assert_eq!(p("1 + 2 * 3").eval(&v), 7.0);
        assert_eq!(p("-a^2").eval(&v), -4.0);
        assert_eq!(p("a^b^2").eval(&v), 2f64.powi(9));
        assert_eq!(p("(a + b) / 2 - 1").eval(&v), 1.5);
        assert_eq!(p("2e-1 * 10").eval(&v), 2.0);
        assert_eq!(p("1.5E+1").eval(&v), 15.0);
        assert!((p("sin(pi/2) + ln(e)").eval(&v) - 2.0).abs() < 1e-15);
    }

    #[test]
    fn tape_matches_tree() {
        let v = [0.7, -1.3, 2.1];
        for src in ["a*b - 3/a + exp(b)", "a^2.5 + a^-2 + sqrt(a)", "tanh(a*b) + tan(t)", "a^b", "abs(b) + sgn(b)"] {
            let e = p(src);
            assert_eq!(e.eval(&v), e.compile().eval(&v), "{src}");
        }
    }

    /// Derivatives against ones derived by hand, at a few points.
    #[test]
    fn derivatives_match_hand_derived() {
        #[allow(clippy::type_complexity)]
        let cases: Vec<(&str, Box<dyn Fn(f64, f64) -> f64>)> = vec![
            // f = a^2 + a + 1 + 10 exp(a) + (a - b)^2 : df/da = 2a + 1 + 10 exp(a) + 2(a - b)
            (
                "a^2 + a + 1 + 10*exp(a) + (a - b)^2",
                Box::new(|a: f64, b: f64| 2.0 * a + 1.0 + 10.0 * a.exp() + 2.0 * (a - b)),
            ),
            ("sin(a*b)", Box::new(|a: f64, b: f64| b * (a * b).cos())),
            ("a/b", Box::new(|_a: f64, b: f64| 1.0 / b)),
            ("b/a", Box::new(|a: f64, b: f64| -b / (a * a))),
            ("ln(a) * sqrt(a)", Box::new(|a: f64, _b: f64| a.sqrt() / a + a.ln() * 0.5 / a.sqrt())),
            ("a^b", Box::new(|a: f64, b: f64| b * a.powf(b - 1.0))),
            ("b^a", Box::new(|a: f64, b: f64| b.powf(a) * b.ln())),
            (
                "tanh(a) + tan(a) - cos(3*a)",
                Box::new(|a: f64, _b: f64| (1.0 - a.tanh().powi(2)) + (1.0 + a.tan().powi(2)) + 3.0 * (3.0 * a).sin()),
            ),
        ];
        for (src, hand) in cases {
            let d = p(src).derivative(0).unwrap().compile();
            for &(a, b) in &[(0.3, 1.7), (1.1, 0.4), (2.5, 3.0)] {
                let got = d.eval(&[a, b, 0.0]);
                let want = hand(a, b);
                assert!((got - want).abs() <= 1e-12 * want.abs().max(1.0), "{src} at ({a},{b}): {got} vs {want}");
            }
        }
    }

    #[test]
    fn second_derivative_of_example2_cost() {
        // d2/da2 of 10 exp(a) + a^2 = 10 exp(a) + 2; d2/dadb of (a-b)^2 = -2
        let f = p("10*exp(a) + a^2 + (a - b)^2");
        let daa = f.derivative(0).unwrap().derivative(0).unwrap();
        let dab = f.derivative(0).unwrap().derivative(1).unwrap();
        assert!((daa.eval(&[0.5, 0.0, 0.0]) - (10.0 * 0.5f64.exp() + 4.0)).abs() < 1e-12);
        assert_eq!(dab.eval(&[0.5, 0.0, 0.0]), -2.0);
    }

    #[test]
    fn errors_say_where_and_what() {
        assert!(
            matches!(parse("a + q", &vars), Err(ExprError::UnknownVariable { column: 5, ref name, .. }) if name == "q")
        );
        assert!(matches!(parse("foo(a)", &vars), Err(ExprError::UnknownFunction { column: 1, .. })));
        assert!(matches!(parse("a +", &vars), Err(ExprError::Syntax { .. })));
        assert!(matches!(parse("(a + b", &vars), Err(ExprError::Syntax { .. })));
        assert!(matches!(parse("a b", &vars), Err(ExprError::Syntax { column: 3, .. })));
        assert!(matches!(parse("", &vars), Err(ExprError::Syntax { .. })));
        assert!(matches!(parse("1.2.3", &vars), Err(ExprError::Syntax { .. })));
        assert_eq!(p("abs(a)").derivative(0), Err(ExprError::NotSmooth("abs")));
        // abs of something that does not depend on the variable is fine
        assert_eq!(p("abs(b) + a").derivative(0).unwrap(), Expr::c(1.0));
        let deep = format!("{}a{}", "(".repeat(500), ")".repeat(500));
        assert!(matches!(parse(&deep, &vars), Err(ExprError::Syntax { .. })));
        assert!(matches!(parse(&"-".repeat(300), &vars), Err(ExprError::Syntax { .. })));
        let long = vec!["a"; 3000].join("+");
        assert!(matches!(parse(&long, &vars), Err(ExprError::Syntax { .. })));
        let ok = vec!["a"; 1000].join("+");
        assert_eq!(p(&ok).derivative(0).unwrap().compile().eval(&[1.0, 0.0, 0.0]), 1000.0);
    }
}
