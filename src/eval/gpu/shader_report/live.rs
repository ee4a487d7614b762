//! Peak live 32-bit registers of an entry point, estimated on naga's own SPIR-V (no optimiser
//! needed): the entry function is laid out as one straight program with every callee expanded
//! at its call (fresh values per call), in the order naga writes the blocks, the dead side of
//! each branch on a constant dropped. Then:
//!
//! - an SSA value (an instruction's result) is live from its definition to its last use; a
//!   value defined before a loop and used inside it stays live to the loop's end (it is needed
//!   again on the next trip);
//! - a function or private variable (naga's `var`s and the tile registers) holds its type's
//!   registers from its first access to its last; when it is accessed in a loop and was live
//!   before the loop, or its first access in the loop is a load (a value carried round the
//!   back edge), it is live over the whole loop; a value loaded from it is the variable
//!   itself (one register, as `mem2reg` makes it), not a copy, and so are a composite's
//!   extracted component, a bitcast and a copy of a value: their uses extend what they read;
//! - widths: a 32-bit scalar is 1 register, a vector or matrix its components, an array or
//!   struct its elements; booleans (predicates) and pointers (addresses of storage and
//!   workgroup arrays, which the compiler folds into the access) count 0; constants are
//!   immediates and count 0.
//!
//! The peak is the largest sum of the widths live across one instruction (its operands whose
//! last use it is count, its result does not). This is a program-order estimate like the one
//! a register allocator starts from: a compiler that hoists loads needs more, one that
//! rematerialises cheap values less.

use std::collections::{HashMap, HashSet};

use super::spirv::{
    Inst, Spirv, OP_ACCESS_CHAIN, OP_BITCAST, OP_COMPOSITE_EXTRACT, OP_COMPOSITE_INSERT,
    OP_COPY_OBJECT, OP_EXT_INST, OP_FUNCTION_CALL, OP_FUNCTION_PARAMETER,
    OP_IN_BOUNDS_ACCESS_CHAIN, OP_LABEL, OP_LOAD, OP_LOOP_MERGE, OP_RETURN_VALUE, OP_STORE,
    OP_VARIABLE, OP_VECTOR_SHUFFLE,
};
use crate::error::{Error, Result};

/// A value of the expanded program: (call instance, SSA id); module-level ids are instance 0.
type Key = (u32, u32);

/// The peak of live registers and where it is.
#[derive(Clone, Debug, PartialEq)]
pub struct Liveness {
    /// Peak live 32-bit registers per thread.
    pub peak: u32,
    /// The function whose instruction the peak is at.
    pub at: String,
    /// Of the peak, registers held in function and private variables.
    pub in_variables: u32,
}

#[derive(Default)]
struct Program {
    /// Position of each instruction's function name (for the report).
    func_at: Vec<u32>,
    func_names: Vec<String>,
    /// Values: definition, width, uses.
    defs: HashMap<Key, (usize, u32)>,
    uses: HashMap<Key, Vec<usize>>,
    /// Register variables: width, accesses (position, is a load).
    vars: HashMap<Key, (u32, Vec<(usize, bool)>)>,
    /// Loops: (header position, merge position).
    loops: Vec<(usize, usize)>,
    /// Pointer (or parameter) aliases to the value or variable they stand for.
    alias: HashMap<Key, Key>,
    instances: u32,
    len: usize,
}

impl Program {
    fn resolve(&self, k: Key) -> Key {
        let mut k = k;
        while let Some(&a) = self.alias.get(&k) {
            k = a;
        }
        k
    }
    fn use_at(&mut self, k: Key, p: usize) {
        let k = self.resolve(k);
        if let Some(v) = self.vars.get_mut(&k) {
            v.1.push((p, true));
        } else if self.defs.contains_key(&k) {
            self.uses.entry(k).or_default().push(p);
        }
    }
    fn access(&mut self, k: Key, p: usize, load: bool) {
        let k = self.resolve(k);
        if let Some(v) = self.vars.get_mut(&k) {
            v.1.push((p, load));
        }
    }
}

/// Words of `inst` that are value operands (not the result type, the result, or literals).
fn operands(inst: &Inst, typed: bool) -> &[u32] {
    let w = &inst.words;
    let from = if typed { 2 } else { 0 };
    let to = match inst.op {
        // Literal component indices follow the composite(s).
        OP_COMPOSITE_EXTRACT => 3,
        OP_COMPOSITE_INSERT => 4,
        OP_VECTOR_SHUFFLE => 4,
        // The memory-access literals follow the pointer (and the stored value).
        OP_LOAD => 3,
        OP_STORE => 2,
        _ => w.len(),
    };
    w.get(from..to.min(w.len())).unwrap_or(&[])
}

/// Expands `name` at the current end of `prog`, with its parameters bound to `args`; returns
/// the keys of the values it returns.
fn expand(
    m: &Spirv,
    prog: &mut Program,
    name: &str,
    args: &[Key],
    depth: usize,
) -> Result<Vec<Key>> {
    if depth > 64 {
        return Err(Error::Gpu(format!(
            "shader report: calls nested too deep at `{name}` (recursion?)"
        )));
    }
    let body = m.alive(m.body(name)?);
    prog.instances += 1;
    let inst_id = prog.instances;
    let fidx = prog.func_names.len() as u32;
    prog.func_names.push(name.to_string());
    let locals: HashSet<u32> = body
        .iter()
        .filter(|i| i.op == OP_VARIABLE)
        .filter_map(|i| i.words.get(1).copied())
        .collect();
    let key = |id: u32| -> Key {
        if m.register_vars.contains_key(&id) && !locals.contains(&id) {
            (0, id)
        } else {
            (inst_id, id)
        }
    };
    let mut params = args.iter();
    let mut returned = Vec::new();
    let mut header = 0;
    let mut open: Vec<(u32, usize)> = Vec::new();
    for inst in &body {
        let p = prog.len;
        prog.len += 1;
        prog.func_at.push(fidx);
        let typed = inst.words.len() >= 2 && m.widths.contains_key(&inst.words[0]);
        match inst.op {
            OP_LABEL => {
                header = p;
                let id = inst.words[0];
                while let Some(&(merge, h)) = open.last() {
                    if merge != id {
                        break;
                    }
                    prog.loops.push((h, p));
                    open.pop();
                }
                continue;
            }
            OP_LOOP_MERGE => {
                open.push((inst.words[0], header));
                continue;
            }
            OP_FUNCTION_PARAMETER => {
                if let Some(&a) = params.next() {
                    prog.alias.insert((inst_id, inst.words[1]), a);
                }
                continue;
            }
            OP_VARIABLE => {
                let id = inst.words[1];
                let w = m.register_vars.get(&id).copied().unwrap_or(0);
                // A constant initializer is not an access: the variable is live from where
                // the code first uses it (naga declares every variable at the top).
                prog.vars.insert((inst_id, id), (w, Vec::new()));
                continue;
            }
            OP_FUNCTION_CALL => {
                let callee = m.callee(inst);
                let call_args: Vec<Key> = inst.words[3..]
                    .iter()
                    .map(|&a| prog.resolve(key(a)))
                    .collect();
                for &a in &call_args {
                    prog.use_at(a, p);
                }
                let rets = expand(m, prog, &callee, &call_args, depth + 1)?;
                let q = prog.len;
                prog.len += 1;
                prog.func_at.push(fidx);
                let w = m.widths.get(&inst.words[0]).copied().unwrap_or(0);
                let res = (inst_id, inst.words[1]);
                prog.defs.insert(res, (q, w));
                for r in rets {
                    prog.use_at(r, q);
                }
                continue;
            }
            OP_RETURN_VALUE => {
                returned.push(prog.resolve(key(inst.words[0])));
                continue;
            }
            // A variable's value read is the variable itself (its register), as a compiler's
            // `mem2reg` makes it; so are a component of a composite and a copy.
            OP_LOAD if m.register_ptrs.contains(&inst.words[2]) => {
                let var = prog.resolve(key(inst.words[2]));
                prog.access(var, p, true);
                prog.alias.insert((inst_id, inst.words[1]), var);
                continue;
            }
            OP_COMPOSITE_EXTRACT | OP_COPY_OBJECT | OP_BITCAST if inst.words.len() > 2 => {
                let of = prog.resolve(key(inst.words[2]));
                prog.use_at(of, p);
                prog.alias.insert((inst_id, inst.words[1]), of);
                continue;
            }
            OP_STORE if m.register_ptrs.contains(&inst.words[0]) => {
                prog.access(key(inst.words[0]), p, false);
                prog.use_at(key(inst.words[1]), p);
                continue;
            }
            OP_ACCESS_CHAIN | OP_IN_BOUNDS_ACCESS_CHAIN
                if m.register_ptrs.contains(&inst.words[2]) =>
            {
                let base = prog.resolve(key(inst.words[2]));
                prog.alias.insert((inst_id, inst.words[1]), base);
                for &o in &inst.words[3..] {
                    prog.use_at(key(o), p);
                }
                continue;
            }
            _ => {}
        }
        let ops = if inst.op == OP_EXT_INST {
            inst.words.get(4..).unwrap_or(&[])
        } else {
            operands(inst, typed)
        };
        for &o in ops {
            prog.use_at(key(o), p);
        }
        if typed {
            let w = m.widths.get(&inst.words[0]).copied().unwrap_or(0);
            prog.defs.insert((inst_id, inst.words[1]), (p, w));
        }
    }
    Ok(returned)
}

/// The last position a value defined at `def` and used at `uses` is live to, loops counted.
fn live_end(def: usize, uses: &[usize], loops: &[(usize, usize)]) -> usize {
    let mut end = uses.iter().copied().max().unwrap_or(def);
    for &u in uses {
        for &(h, m) in loops {
            if def < h && h <= u && u < m {
                end = end.max(m);
            }
        }
    }
    end
}

/// The live interval of a variable with `accesses` (position, is a load), loops counted.
fn var_interval(accesses: &[(usize, bool)], loops: &[(usize, usize)]) -> Option<(usize, usize)> {
    let mut start = accesses.iter().map(|a| a.0).min()?;
    let mut end = accesses.iter().map(|a| a.0).max()?;
    for &(h, m) in loops {
        let inside: Vec<&(usize, bool)> = accesses.iter().filter(|a| h <= a.0 && a.0 < m).collect();
        let Some(first) = inside.iter().min_by_key(|a| a.0) else {
            continue;
        };
        if start < h || first.1 {
            start = start.min(h);
            end = end.max(m);
        }
    }
    Some((start, end))
}

/// Peak live registers of entry point `entry` of `m` (see the module docs).
pub(super) fn liveness(m: &Spirv, entry: &str) -> Result<Liveness> {
    let mut prog = Program::default();
    // Private variables (function variables get their own per call).
    for (&id, &w) in &m.register_vars {
        prog.vars.insert((0, id), (w, Vec::new()));
    }
    expand(m, &mut prog, entry, &[], 0)?;
    let len = prog.len + 1;
    // Difference arrays of all live registers and of those in variables; a value is live at
    // positions (start, end].
    let mut all = vec![0i64; len + 1];
    let mut vars = vec![0i64; len + 1];
    for (k, &(def, w)) in &prog.defs {
        if w == 0 {
            continue;
        }
        let Some(uses) = prog.uses.get(k) else {
            continue;
        };
        let end = live_end(def, uses, &prog.loops);
        if end > def {
            all[def + 1] += i64::from(w);
            all[end + 1] -= i64::from(w);
        }
    }
    for (w, acc) in prog.vars.values() {
        if *w == 0 {
            continue;
        }
        if let Some((s, e)) = var_interval(acc, &prog.loops) {
            if e > s {
                for d in [&mut all, &mut vars] {
                    d[s + 1] += i64::from(*w);
                    d[e + 1] -= i64::from(*w);
                }
            }
        }
    }
    let (mut live, mut in_vars) = (0i64, 0i64);
    let mut best = (0i64, 0i64, 0usize);
    for p in 0..len {
        live += all[p];
        in_vars += vars[p];
        if live > best.0 {
            best = (live, in_vars, p);
        }
    }
    let at = prog
        .func_at
        .get(best.2.min(prog.func_at.len().saturating_sub(1)))
        .and_then(|&f| prog.func_names.get(f as usize))
        .cloned()
        .unwrap_or_default();
    Ok(Liveness {
        peak: u32::try_from(best.0).unwrap_or(u32::MAX),
        at,
        in_variables: u32::try_from(best.1).unwrap_or(u32::MAX),
    })
}
