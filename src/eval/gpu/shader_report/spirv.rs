//! naga's SPIR-V of a kernel, cut into functions, and the executed-instruction counter of the
//! shader report (rules in the parent module's docs and `docs/PERFORMANCE.md`).

use std::collections::{HashMap, HashSet};

use crate::error::{Error, Result};
use crate::eval::gpu::KernelLayout;

// SPIR-V opcodes read here.
pub(super) const OP_NAME: u32 = 5;
pub(super) const OP_LINE: u32 = 8;
pub(super) const OP_EXT_INST: u32 = 12;
pub(super) const OP_FUNCTION: u32 = 54;
pub(super) const OP_FUNCTION_PARAMETER: u32 = 55;
pub(super) const OP_FUNCTION_END: u32 = 56;
pub(super) const OP_FUNCTION_CALL: u32 = 57;
pub(super) const OP_VARIABLE: u32 = 59;
pub(super) const OP_LOAD: u32 = 61;
pub(super) const OP_STORE: u32 = 62;
pub(super) const OP_ACCESS_CHAIN: u32 = 65;
pub(super) const OP_IN_BOUNDS_ACCESS_CHAIN: u32 = 66;
pub(super) const OP_COMPOSITE_CONSTRUCT: u32 = 80;
pub(super) const OP_COMPOSITE_EXTRACT: u32 = 81;
pub(super) const OP_COMPOSITE_INSERT: u32 = 82;
pub(super) const OP_VECTOR_SHUFFLE: u32 = 79;
pub(super) const OP_COPY_OBJECT: u32 = 83;
pub(super) const OP_BITCAST: u32 = 124;
pub(super) const OP_CONTROL_BARRIER: u32 = 224;
pub(super) const OP_PHI: u32 = 245;
pub(super) const OP_LOOP_MERGE: u32 = 246;
pub(super) const OP_SELECTION_MERGE: u32 = 247;
pub(super) const OP_LABEL: u32 = 248;
pub(super) const OP_BRANCH: u32 = 249;
pub(super) const OP_RETURN: u32 = 253;
pub(super) const OP_RETURN_VALUE: u32 = 254;
pub(super) const OP_NO_LINE: u32 = 317;
pub(super) const OP_CONSTANT_TRUE: u32 = 41;
pub(super) const OP_CONSTANT: u32 = 43;
pub(super) const OP_EXT_INST_IMPORT: u32 = 11;
pub(super) const OP_TYPE_VOID: u32 = 19;
pub(super) const OP_TYPE_BOOL: u32 = 20;
pub(super) const OP_TYPE_INT: u32 = 21;
pub(super) const OP_TYPE_FLOAT: u32 = 22;
pub(super) const OP_TYPE_VECTOR: u32 = 23;
pub(super) const OP_TYPE_MATRIX: u32 = 24;
pub(super) const OP_TYPE_ARRAY: u32 = 28;
pub(super) const OP_TYPE_RUNTIME_ARRAY: u32 = 29;
pub(super) const OP_TYPE_STRUCT: u32 = 30;
pub(super) const OP_TYPE_POINTER: u32 = 32;
pub(super) const OP_TYPE_FUNCTION: u32 = 33;
pub(super) const OP_CONSTANT_FALSE: u32 = 42;
pub(super) const OP_CONSTANT_NULL: u32 = 46;
pub(super) const OP_BRANCH_CONDITIONAL: u32 = 250;
pub(super) const OP_SWITCH: u32 = 251;
pub(super) const GLSL_FMA: u32 = 50;
pub(super) const STORAGE_PRIVATE: u32 = 6;
pub(super) const STORAGE_FUNCTION: u32 = 7;

/// Executed instructions of one function call (callees included).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Count {
    /// Instructions a GPU issues.
    pub instructions: f64,
    /// Of which fused multiply-adds.
    pub fmas: f64,
    /// Workgroup barriers.
    pub barriers: f64,
}

impl std::ops::AddAssign for Count {
    fn add_assign(&mut self, o: Count) {
        self.instructions += o.instructions;
        self.fmas += o.fmas;
        self.barriers += o.barriers;
    }
}

impl std::ops::Mul<f64> for Count {
    type Output = Count;
    fn mul(self, k: f64) -> Count {
        Count {
            instructions: self.instructions * k,
            fmas: self.fmas * k,
            barriers: self.barriers * k,
        }
    }
}

/// One instruction: its opcode and operand words.
pub(super) struct Inst {
    pub(super) op: u32,
    pub(super) words: Vec<u32>,
}

/// A SPIR-V module cut into named functions, with what the counter and the liveness estimate
/// read of its declarations.
pub(super) struct Spirv {
    pub(super) functions: HashMap<String, Vec<Inst>>,
    pub(super) names: HashMap<u32, String>,
    /// Pointers to function and private variables (registers), and the variables.
    pub(super) register_ptrs: HashSet<u32>,
    /// Function and private variables: id → 32-bit registers of their contents.
    pub(super) register_vars: HashMap<u32, u32>,
    /// Boolean constants.
    pub(super) constants: HashMap<u32, bool>,
    /// Type ids → 32-bit registers of a value of that type (bools and pointers 0).
    pub(super) widths: HashMap<u32, u32>,
    pub(super) glsl: u32,
}

/// A structured selection of a function body, as positions in it: the `OpSelectionMerge` at
/// `at`, its true side `[then, other)`, its false side `[other, end)` (empty when the false
/// target is the merge).
#[derive(Clone, Copy, Debug)]
pub(super) struct Selection {
    pub(super) at: usize,
    pub(super) then: usize,
    pub(super) other: usize,
    pub(super) end: usize,
}

impl Spirv {
    pub(super) fn parse(words: &[u32]) -> Result<Spirv> {
        if words.len() < 5 || words[0] != 0x0723_0203 {
            return Err(Error::Gpu("shader report: not a SPIR-V module".into()));
        }
        let mut names = HashMap::new();
        let mut functions = HashMap::new();
        let mut register_ptrs = HashSet::new();
        let mut register_vars = HashMap::new();
        let mut constants = HashMap::new();
        let mut ints: HashMap<u32, u32> = HashMap::new();
        let mut widths: HashMap<u32, u32> = HashMap::new();
        let mut pointee: HashMap<u32, u32> = HashMap::new();
        let mut glsl = u32::MAX;
        let mut current: Option<(u32, Vec<Inst>)> = None;
        let mut i = 5;
        while i < words.len() {
            let op = words[i] & 0xffff;
            let len = (words[i] >> 16).max(1) as usize;
            if i + len > words.len() {
                return Err(Error::Gpu(format!(
                    "shader report: SPIR-V instruction at word {i} runs past the module"
                )));
            }
            let w = words[i + 1..i + len].to_vec();
            let arg = |k: usize| w.get(k).copied().unwrap_or(0);
            match op {
                OP_NAME => {
                    let bytes: Vec<u8> = w[1..].iter().flat_map(|x| x.to_le_bytes()).collect();
                    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
                    names.insert(arg(0), String::from_utf8_lossy(&bytes[..end]).into_owned());
                }
                OP_EXT_INST_IMPORT => glsl = arg(0),
                OP_CONSTANT_TRUE => {
                    constants.insert(arg(1), true);
                }
                // A bool OpConstantNull is false (a branch condition is a bool).
                OP_CONSTANT_FALSE | OP_CONSTANT_NULL => {
                    constants.insert(arg(1), false);
                }
                OP_CONSTANT => {
                    ints.insert(arg(1), arg(2));
                }
                OP_TYPE_BOOL => {
                    widths.insert(arg(0), 0);
                }
                OP_TYPE_INT | OP_TYPE_FLOAT => {
                    widths.insert(arg(0), arg(1).div_ceil(32));
                }
                OP_TYPE_VECTOR | OP_TYPE_MATRIX => {
                    let c = widths.get(&arg(1)).copied().unwrap_or(0);
                    widths.insert(arg(0), c * arg(2));
                }
                OP_TYPE_ARRAY => {
                    let c = widths.get(&arg(1)).copied().unwrap_or(0);
                    let n = ints.get(&arg(2)).copied().unwrap_or(0);
                    widths.insert(arg(0), c.saturating_mul(n));
                }
                OP_TYPE_STRUCT => {
                    let sum = w[1..]
                        .iter()
                        .map(|m| widths.get(m).copied().unwrap_or(0))
                        .sum();
                    widths.insert(arg(0), sum);
                }
                OP_TYPE_POINTER => {
                    widths.insert(arg(0), 0);
                    pointee.insert(arg(0), arg(2));
                }
                OP_TYPE_VOID | OP_TYPE_FUNCTION | OP_TYPE_RUNTIME_ARRAY => {
                    widths.insert(arg(0), 0);
                }
                OP_VARIABLE if matches!(arg(2), STORAGE_PRIVATE | STORAGE_FUNCTION) => {
                    register_ptrs.insert(arg(1));
                    let ty = pointee.get(&arg(0)).copied().unwrap_or(0);
                    register_vars.insert(arg(1), widths.get(&ty).copied().unwrap_or(0));
                }
                OP_ACCESS_CHAIN | OP_IN_BOUNDS_ACCESS_CHAIN if register_ptrs.contains(&arg(2)) => {
                    register_ptrs.insert(arg(1));
                }
                _ => {}
            }
            match op {
                OP_FUNCTION => current = Some((arg(1), Vec::new())),
                OP_FUNCTION_END => {
                    if let Some((id, body)) = current.take() {
                        let name = names.get(&id).cloned().unwrap_or(id.to_string());
                        functions.insert(name, body);
                    }
                }
                _ => {
                    if let Some((_, body)) = current.as_mut() {
                        body.push(Inst { op, words: w });
                    }
                }
            }
            i += len;
        }
        Ok(Spirv {
            functions,
            names,
            register_ptrs,
            register_vars,
            constants,
            widths,
            glsl,
        })
    }

    /// The body of function `name`.
    pub(super) fn body(&self, name: &str) -> Result<&[Inst]> {
        self.functions
            .get(name)
            .map(Vec::as_slice)
            .ok_or_else(|| Error::Gpu(format!("shader report: no function `{name}` in the SPIR-V")))
    }

    /// The name of the function an `OpFunctionCall` calls.
    pub(super) fn callee(&self, inst: &Inst) -> String {
        self.names
            .get(&inst.words[2])
            .cloned()
            .unwrap_or_else(|| inst.words[2].to_string())
    }

    /// Instructions a GPU compiler removes (see the module docs).
    pub(super) fn free(&self, inst: &Inst) -> bool {
        match inst.op {
            OP_LABEL
            | OP_LOOP_MERGE
            | OP_SELECTION_MERGE
            | OP_BRANCH
            | OP_RETURN
            | OP_RETURN_VALUE
            | OP_FUNCTION_PARAMETER
            | OP_VARIABLE
            | OP_LINE
            | OP_NO_LINE
            | OP_PHI
            | OP_COMPOSITE_CONSTRUCT
            | OP_COMPOSITE_EXTRACT
            | OP_COPY_OBJECT
            | OP_BITCAST
            | OP_FUNCTION_CALL => true,
            OP_LOAD => self.register_ptrs.contains(&inst.words[2]),
            OP_STORE => self.register_ptrs.contains(&inst.words[0]),
            OP_ACCESS_CHAIN | OP_IN_BOUNDS_ACCESS_CHAIN => {
                self.register_ptrs.contains(&inst.words[1])
            }
            _ => false,
        }
    }

    /// `body` without its blocks that cannot run once each branch on a constant (`if
    /// (SAMPLED)`) goes its one way: the blocks reachable from the entry block, following
    /// every branch's targets except a constant branch's dead side. So both the dead side of
    /// an `if`/`else` and the rest of a function after `if (SAMPLED) { return ...; }` are
    /// dropped. A constant branch itself is kept (the counter skips it).
    pub(super) fn alive<'a>(&self, body: &'a [Inst]) -> Vec<&'a Inst> {
        // Blocks: (label, first, end) positions; instructions before the first label
        // (the function and its parameters) are kept.
        let mut blocks: Vec<(u32, usize, usize)> = Vec::new();
        for (k, inst) in body.iter().enumerate() {
            if inst.op == OP_LABEL {
                if let Some(last) = blocks.last_mut() {
                    last.2 = k;
                }
                blocks.push((inst.words[0], k, body.len()));
            }
        }
        let Some(&(_, first, _)) = blocks.first() else {
            return body.iter().collect();
        };
        let index: HashMap<u32, usize> = blocks
            .iter()
            .enumerate()
            .map(|(b, &(label, _, _))| (label, b))
            .collect();
        let mut reached = vec![false; blocks.len()];
        let mut todo = vec![0];
        reached[0] = true;
        while let Some(b) = todo.pop() {
            let (_, from, to) = blocks[b];
            for inst in &body[from..to] {
                let targets: Vec<u32> = match inst.op {
                    OP_BRANCH => vec![inst.words[0]],
                    OP_BRANCH_CONDITIONAL => match self.constants.get(&inst.words[0]) {
                        Some(&true) => vec![inst.words[1]],
                        Some(&false) => vec![inst.words[2]],
                        None => vec![inst.words[1], inst.words[2]],
                    },
                    // Selector, default, then (literal, label) pairs of 32-bit literals.
                    OP_SWITCH => std::iter::once(inst.words[1])
                        .chain(inst.words[2..].iter().skip(1).step_by(2).copied())
                        .collect(),
                    _ => continue,
                };
                for t in targets {
                    if let Some(&next) = index.get(&t) {
                        if !reached[next] {
                            reached[next] = true;
                            todo.push(next);
                        }
                    }
                }
            }
        }
        let mut out: Vec<&Inst> = body[..first].iter().collect();
        for (b, &(_, from, to)) in blocks.iter().enumerate() {
            if reached[b] {
                out.extend(&body[from..to]);
            }
        }
        out
    }

    /// Executed instructions of one call of `name`; `trips(function, k)` is the trip count of
    /// the k-th loop of a function, and `skip` the callees left out (counted apart).
    pub(super) fn count(
        &self,
        name: &str,
        trips: &dyn Fn(&str, usize) -> f64,
        skip: &[&str],
    ) -> Result<Count> {
        let body = self.alive(self.body(name)?);
        self.count_insts(name, &body, trips, skip)
    }

    /// Executed instructions of the straight run `insts` of function `name` (see [`count`]).
    pub(super) fn count_insts(
        &self,
        name: &str,
        insts: &[&Inst],
        trips: &dyn Fn(&str, usize) -> f64,
        skip: &[&str],
    ) -> Result<Count> {
        let mut total = Count::default();
        // Open loops: (merge label, multiplier inside).
        let mut stack: Vec<(u32, f64)> = Vec::new();
        let mut mult = 1.0;
        let mut loops = 0;
        for inst in insts {
            if inst.op == OP_BRANCH_CONDITIONAL && self.constants.contains_key(&inst.words[0]) {
                continue;
            }
            if inst.op == OP_LABEL {
                while stack.last().is_some_and(|&(m, _)| m == inst.words[0]) {
                    stack.pop();
                    mult = stack.last().map_or(1.0, |&(_, m)| m);
                }
                continue;
            }
            if inst.op == OP_LOOP_MERGE {
                mult *= trips(name, loops);
                loops += 1;
                stack.push((inst.words[0], mult));
                continue;
            }
            if inst.op == OP_FUNCTION_CALL {
                let callee = self.callee(inst);
                if !skip.contains(&callee.as_str()) {
                    total += self.count(&callee, trips, skip)? * mult;
                }
                continue;
            }
            if self.free(inst) {
                continue;
            }
            total.instructions += mult;
            if inst.op == OP_EXT_INST && inst.words[2] == self.glsl && inst.words[3] == GLSL_FMA {
                total.fmas += mult;
            }
            if inst.op == OP_CONTROL_BARRIER {
                total.barriers += mult;
            }
        }
        Ok(total)
    }

    /// The structured selections of `body` (positions in it).
    pub(super) fn selections(body: &[&Inst]) -> Vec<Selection> {
        let label: HashMap<u32, usize> = body
            .iter()
            .enumerate()
            .filter(|(_, i)| i.op == OP_LABEL)
            .map(|(k, i)| (i.words[0], k))
            .collect();
        let mut out = Vec::new();
        for (k, inst) in body.iter().enumerate() {
            if inst.op != OP_SELECTION_MERGE {
                continue;
            }
            let Some(br) = body.get(k + 1).filter(|b| b.op == OP_BRANCH_CONDITIONAL) else {
                continue;
            };
            let pos = |id: u32| label.get(&id).copied();
            let (Some(end), Some(then), Some(other)) =
                (pos(inst.words[0]), pos(br.words[1]), pos(br.words[2]))
            else {
                continue;
            };
            out.push(Selection {
                at: k,
                then,
                other: if other == end { end } else { other },
                end,
            });
        }
        out
    }

    /// The loops of `body`: (position of the header's label, of the `OpLoopMerge`, of the
    /// merge label).
    pub(super) fn loops(body: &[&Inst]) -> Vec<(usize, usize, usize)> {
        let mut out = Vec::new();
        let mut header = 0;
        for (k, inst) in body.iter().enumerate() {
            if inst.op == OP_LABEL {
                header = k;
            }
            if inst.op == OP_LOOP_MERGE {
                let merge = inst.words[0];
                if let Some(end) = body
                    .iter()
                    .position(|i| i.op == OP_LABEL && i.words[0] == merge)
                {
                    out.push((header, k, end));
                }
            }
        }
        out
    }
}

/// naga's SPIR-V of `layout`'s rollout entry point, trusted or checked as wgpu would make it.
pub(super) fn spirv(layout: &KernelLayout, checked: bool) -> Result<Vec<u32>> {
    spirv_of(&layout.source(), layout.rollout_entry(), checked)
}

/// [`spirv`] of the module built with subgroup operations ([`KernelLayout::source_with`]).
pub(super) fn spirv_with_subgroups(layout: &KernelLayout, checked: bool) -> Result<Vec<u32>> {
    spirv_of(&layout.source_with(true), layout.rollout_entry(), checked)
}

/// naga's SPIR-V of entry point `entry` of the WGSL module `source` (validated with the
/// subgroup capability, which a module without subgroup operations does not use).
pub(super) fn spirv_of(source: &str, entry: &str, checked: bool) -> Result<Vec<u32>> {
    use naga::back::spv;
    use naga::proc::{BoundsCheckPolicies, BoundsCheckPolicy};
    use naga::valid::{Capabilities, ShaderStages, SubgroupOperationSet, ValidationFlags};
    let module = naga::front::wgsl::parse_str(source)
        .map_err(|e| Error::Gpu(format!("shader report: {}", e.emit_to_string(source))))?;
    let info = naga::valid::Validator::new(ValidationFlags::all(), Capabilities::SUBGROUP)
        .subgroup_stages(ShaderStages::COMPUTE)
        .subgroup_operations(SubgroupOperationSet::BASIC | SubgroupOperationSet::ARITHMETIC)
        .validate(&module)
        .map_err(|e| Error::Gpu(format!("shader report: {}", e.emit_to_string(source))))?;
    let policy = if checked {
        BoundsCheckPolicy::Restrict
    } else {
        BoundsCheckPolicy::Unchecked
    };
    let options = spv::Options {
        flags: spv::WriterFlags::DEBUG,
        bounds_check_policies: BoundsCheckPolicies {
            index: policy,
            buffer: policy,
            image_load: policy,
            binding_array: policy,
        },
        force_loop_bounding: checked,
        ..Default::default()
    };
    let pipeline = spv::PipelineOptions {
        shader_stage: naga::ShaderStage::Compute,
        entry_point: entry.to_string(),
    };
    spv::write_vec(&module, &info, &options, Some(&pipeline))
        .map_err(|e| Error::Gpu(format!("shader report: SPIR-V: {e}")))
}
