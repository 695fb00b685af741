//! The instructions of QEMU's log: their classes, operands, and the pointer arithmetic the
//! model follows.

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Kind {
    /// Data processing, 1 cycle (writes to PC are branches).
    Alu,
    /// Compare/test: 1 cycle, no destination.
    Compare,
    /// IT: 1 cycle.
    It,
    Mul,
    Mla,
    Div,
    /// LDR/LDRB/LDRH/LDRSB/LDRSH.
    Load,
    Store,
    LoadDual,
    StoreDual,
    /// LDM/POP with N registers.
    LoadMulti,
    StoreMulti,
    /// B, BL, BX, BLX, CBZ, CBNZ (conditional or not).
    Branch,
    /// TBB/TBH.
    Table,
    FpAlu,
    /// VMOV of two core registers.
    FpMove2,
    FpMac,
    FpDiv,
    FpLoad,
    FpStore,
    FpLoadMulti,
    FpStoreMulti,
    /// Anything else: 1 cycle.
    Other,
}

/// How an instruction addresses memory.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct Mem {
    pub(super) base: u8,
    /// Immediate offset (pre-indexed) or register offset (`index`, shifted left).
    pub(super) offset: i64,
    pub(super) index: Option<(u8, u32)>,
    /// Offset added to the base after the access (post-index), and write-back.
    pub(super) post: bool,
    pub(super) writeback: bool,
    /// LDM/STM: decrement before.
    pub(super) decrement: bool,
}

/// An instruction as the cost model needs it, decoded once per translated block.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct Insn {
    pub(super) addr: u32,
    pub(super) size: u32,
    pub(super) kind: Kind,
    /// Conditional branch (taken or not).
    pub(super) conditional: bool,
    /// Writes the PC (a branch).
    pub(super) writes_pc: bool,
    /// Words transferred (LDM/STM/VLDM/...: N).
    pub(super) words: u32,
    pub(super) mem: Option<Mem>,
    /// Integer registers written (bit i = r_i), besides a write-back base.
    pub(super) int_dest: u16,
    /// How the destination is computed, when it can be followed.
    pub(super) eval: Eval,
    /// FPU registers mentioned (bit i = s_i), and those loaded.
    pub(super) fp_regs: u32,
    pub(super) fp_loaded: u32,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Eval {
    None,
    /// rd = imm
    Const(u8, u32),
    /// rd = rn + imm
    AddImm(u8, u8, i64),
    /// rd = rn + (rm << shift) (or minus)
    AddReg(u8, u8, u8, u32, bool),
    /// rd = (rd & 0xffff) | imm << 16
    Movt(u8, u32),
}

pub(super) fn int_reg(text: &str) -> Option<u8> {
    let t = text.trim().trim_end_matches('!');
    Some(match t {
        "sb" => 9,
        "sl" => 10,
        "fp" => 11,
        "ip" => 12,
        "sp" => 13,
        "lr" => 14,
        "pc" => 15,
        _ => {
            let n: u8 = t.strip_prefix('r')?.parse().ok()?;
            if n > 15 {
                return None;
            }
            n
        }
    })
}

/// FPU register bits: s_i -> bit i, d_i -> bits 2i, 2i + 1.
pub(super) fn fp_reg(text: &str) -> Option<u32> {
    let t = text.trim();
    if let Some(n) = t.strip_prefix('s').and_then(|n| n.parse::<u32>().ok()) {
        return (n < 32).then(|| 1u32 << n);
    }
    if let Some(n) = t.strip_prefix('d').and_then(|n| n.parse::<u32>().ok()) {
        return (n < 16).then(|| 3u32 << (2 * n));
    }
    None
}

pub(super) fn imm(text: &str) -> Option<i64> {
    let t = text.trim().strip_prefix('#')?;
    let (neg, t) = match t.strip_prefix('-') {
        Some(rest) => (true, rest),
        None => (false, t),
    };
    let v = match t.strip_prefix("0x") {
        Some(hex) => i64::from_str_radix(hex, 16).ok()?,
        None => t.parse::<i64>().ok()?,
    };
    Some(if neg { -v } else { v })
}

/// Splits operands at the commas outside brackets and braces.
pub(super) fn operands(text: &str) -> Vec<&str> {
    let mut out = Vec::new();
    let (mut depth, mut start) = (0i32, 0usize);
    for (i, c) in text.char_indices() {
        match c {
            '[' | '{' => depth += 1,
            ']' | '}' => depth -= 1,
            ',' if depth == 0 => {
                out.push(text[start..i].trim());
                start = i + 1;
            }
            _ => {}
        }
    }
    let last = text[start..].trim();
    if !last.is_empty() {
        out.push(last);
    }
    out
}

/// The registers of a list `{r4, r5, lr}` or `{s16-s19}`: (integer bits, FPU bits, words).
pub(super) fn reg_list(text: &str) -> (u16, u32, u32) {
    let inner = text.trim().trim_start_matches('{').trim_end_matches('}');
    let (mut ints, mut fps, mut words) = (0u16, 0u32, 0u32);
    for item in inner.split(',') {
        let item = item.trim();
        let (lo, hi) = item.split_once('-').unwrap_or((item, item));
        if let (Some(a), Some(b)) = (int_reg(lo), int_reg(hi)) {
            for r in a..=b {
                ints |= 1 << r;
                words += 1;
            }
        } else if let (Some(a), Some(b)) = (fp_reg(lo), fp_reg(hi)) {
            let (a, b) = (a.trailing_zeros(), 31 - b.leading_zeros());
            for r in a..=b {
                fps |= 1 << r;
                words += 1;
            }
        }
    }
    (ints, fps, words)
}

pub(super) const CONDITIONS: [&str; 16] =
    ["eq", "ne", "cs", "hs", "cc", "lo", "mi", "pl", "vs", "vc", "hi", "ls", "ge", "lt", "gt", "le"];

pub(super) fn strip_condition(m: &str) -> Option<&str> {
    let n = m.len().checked_sub(2)?;
    CONDITIONS.contains(&m.get(n..)?).then(|| &m[..n])
}

pub(super) fn kind_of(base: &str) -> Option<Kind> {
    use Kind::*;
    Some(match base {
        "mov" | "mvn" | "add" | "adc" | "sub" | "sbc" | "rsb" | "and" | "orr" | "orn" | "eor" | "bic" | "lsl"
        | "lsr" | "asr" | "ror" | "rrx" | "movw" | "movt" | "ubfx" | "sbfx" | "bfi" | "bfc" | "uxtb" | "uxth"
        | "sxtb" | "sxth" | "uxtab" | "uxtah" | "sxtab" | "sxtah" | "uxtb16" | "sxtb16" | "clz" | "rbit" | "rev"
        | "rev16" | "revsh" | "addw" | "subw" | "adr" | "neg" | "sel" | "usat" | "ssat" | "pkhbt" | "pkhtb"
        | "qadd" | "qsub" | "uadd8" | "usub8" | "sadd16" | "ssub16" | "uadd16" | "usub16" | "mrs" | "msr" => Alu,
        "cmp" | "cmn" | "tst" | "teq" => Compare,
        "mul" | "umull" | "smull" | "umlal" | "smlal" | "smlad" | "smladx" | "smlsd" | "smlsdx" | "smuad"
        | "smuadx" | "smusd" | "smlald" | "smlsld" | "smulbb" | "smulbt" | "smultb" | "smultt" | "smulwb"
        | "smulwt" | "smlabb" | "smlabt" | "smlatb" | "smlatt" | "smlawb" | "smlawt" | "smmul" | "smmulr" | "smmla"
        | "smmls" | "umaal" | "usad8" | "usada8" => Mul,
        "mla" | "mls" => Mla,
        "sdiv" | "udiv" => Div,
        "ldr" | "ldrb" | "ldrh" | "ldrsb" | "ldrsh" | "ldrex" | "ldrexb" | "ldrexh" | "ldrt" => Load,
        "str" | "strb" | "strh" | "strex" | "strexb" | "strexh" | "strt" => Store,
        "ldrd" => LoadDual,
        "strd" => StoreDual,
        "ldm" | "ldmia" | "ldmdb" | "ldmfd" | "ldmea" | "pop" => LoadMulti,
        "stm" | "stmia" | "stmdb" | "stmfd" | "stmea" | "push" => StoreMulti,
        "b" | "bl" | "blx" | "bx" | "cbz" | "cbnz" => Branch,
        "tbb" | "tbh" => Table,
        "vadd" | "vsub" | "vmul" | "vnmul" | "vabs" | "vneg" | "vcmp" | "vcmpe" | "vcvt" | "vcvtr" | "vcvtt"
        | "vcvtb" | "vmov" | "vmrs" | "vmsr" => FpAlu,
        "vmla" | "vmls" | "vnmla" | "vnmls" | "vfma" | "vfms" | "vfnma" | "vfnms" => FpMac,
        "vdiv" | "vsqrt" => FpDiv,
        "vldr" => FpLoad,
        "vstr" => FpStore,
        "vldm" | "vldmia" | "vldmdb" | "vpop" => FpLoadMulti,
        "vstm" | "vstmia" | "vstmdb" | "vpush" => FpStoreMulti,
        "nop" | "cpsid" | "cpsie" | "dmb" | "dsb" | "isb" | "bkpt" | "svc" | "wfi" | "wfe" | "sev" | "yield" => Other,
        _ => return None,
    })
}

/// The kind of a mnemonic as the disassembler prints it (`adds`, `movne.w`, `vmla.f32`,
/// `beq`, `itte`), and whether it is a conditional branch.
pub(super) fn classify(mnemonic: &str) -> (Kind, bool, &str) {
    let m = mnemonic.trim_end_matches(".w").trim_end_matches(".n");
    let base = m.split('.').next().unwrap_or(m);
    if base.len() >= 2 && base.starts_with("it") && base[2..].chars().all(|c| c == 't' || c == 'e') {
        return (Kind::It, false, "it");
    }
    if let Some(k) = kind_of(base) {
        return (k, false, base);
    }
    // A conditional branch (`bne`, `bxeq`), then a condition and/or an `s` suffix.
    if let Some(stem) = strip_condition(base)
        && matches!(stem, "b" | "bx" | "blx" | "bl")
    {
        return (Kind::Branch, true, stem);
    }
    let candidates =
        [strip_condition(base), base.strip_suffix('s'), strip_condition(base).and_then(|s| s.strip_suffix('s'))];
    for stem in candidates.into_iter().flatten() {
        if let Some(k) = kind_of(stem) {
            return (k, false, stem);
        }
    }
    (Kind::Other, false, base)
}

pub(super) fn parse_mem(ops: &[&str]) -> Option<Mem> {
    let (at, text) = ops.iter().enumerate().find(|(_, o)| o.starts_with('['))?;
    let close = text.find(']')?;
    let inner: Vec<&str> = text[1..close].split(',').map(str::trim).collect();
    let base = int_reg(inner.first()?)?;
    let mut mem = Mem { base, offset: 0, index: None, post: false, writeback: false, decrement: false };
    if let Some(second) = inner.get(1) {
        if let Some(v) = imm(second) {
            mem.offset = v;
        } else if let Some(r) = int_reg(second) {
            let shift = inner.get(2).and_then(|s| s.strip_prefix("lsl")).and_then(imm).unwrap_or(0);
            mem.index = Some((r, shift as u32));
        }
    }
    if text[close + 1..].trim_start().starts_with('!') {
        mem.writeback = true;
    }
    if let Some(v) = ops.get(at + 1).and_then(|o| imm(o)) {
        mem.offset = v;
        mem.post = true;
        mem.writeback = true;
    }
    Some(mem)
}

impl Insn {
    /// One line of QEMU's `in_asm` log: `0x00000404:  4812       ldr      r0, [pc, #0x48]`.
    pub(super) fn parse(line: &str) -> Option<Insn> {
        let (addr, rest) = line.split_once(':')?;
        let addr = u32::from_str_radix(addr.trim().strip_prefix("0x")?, 16).ok()?;
        let (first, rest) = rest.trim_start().split_once(char::is_whitespace)?;
        let half = u16::from_str_radix(first, 16).ok()?;
        // A 32-bit Thumb-2 instruction starts with 0b11101, 0b11110 or 0b11111.
        let (size, rest) =
            if half >= 0xE800 { (4, rest.trim_start().split_once(char::is_whitespace)?.1) } else { (2, rest) };
        let rest = rest.trim_start();
        let (mnemonic, ops_text) = rest.split_once(char::is_whitespace).unwrap_or((rest, ""));
        let ops_text = ops_text.trim();
        let ops = operands(ops_text);
        let (kind, conditional, base) = classify(mnemonic);
        let mut insn = Insn {
            addr,
            size,
            kind,
            conditional,
            writes_pc: false,
            words: 0,
            mem: None,
            int_dest: 0,
            eval: Eval::None,
            fp_regs: 0,
            fp_loaded: 0,
        };
        for op in &ops {
            if let Some(bits) = fp_reg(op) {
                insn.fp_regs |= bits;
            }
        }
        let first_int = ops.first().and_then(|o| int_reg(o));
        match kind {
            Kind::LoadMulti | Kind::StoreMulti | Kind::FpLoadMulti | Kind::FpStoreMulti => {
                let list = ops.iter().find(|o| o.starts_with('{')).copied().unwrap_or("{}");
                let (ints, fps, n) = reg_list(list);
                insn.words = n;
                insn.fp_regs |= fps;
                let push_pop = matches!(base, "push" | "pop" | "vpush" | "vpop");
                let base_reg = if push_pop { Some(13) } else { first_int };
                if let Some(b) = base_reg {
                    insn.mem = Some(Mem {
                        base: b,
                        offset: 0,
                        index: None,
                        post: false,
                        writeback: push_pop || ops.first().is_some_and(|o| o.ends_with('!')),
                        decrement: matches!(
                            base,
                            "push" | "vpush" | "stmdb" | "stmfd" | "ldmdb" | "ldmea" | "vldmdb" | "vstmdb"
                        ),
                    });
                }
                if kind == Kind::LoadMulti {
                    insn.int_dest = ints;
                    insn.writes_pc = ints & (1 << 15) != 0;
                }
                if kind == Kind::FpLoadMulti {
                    insn.fp_loaded = fps;
                }
            }
            Kind::Load | Kind::Store | Kind::LoadDual | Kind::StoreDual | Kind::FpLoad | Kind::FpStore => {
                insn.mem = parse_mem(&ops);
                insn.words = match kind {
                    Kind::LoadDual | Kind::StoreDual => 2,
                    Kind::FpLoad | Kind::FpStore if insn.fp_regs.count_ones() == 2 => 2,
                    _ => 1,
                };
                match kind {
                    Kind::Load => {
                        insn.int_dest = first_int.map_or(0, |r| 1 << r);
                        insn.writes_pc = first_int == Some(15);
                    }
                    Kind::LoadDual => {
                        for o in ops.iter().take(2) {
                            insn.int_dest |= int_reg(o).map_or(0, |r| 1 << r);
                        }
                    }
                    Kind::FpLoad => insn.fp_loaded = insn.fp_regs,
                    _ => {}
                }
            }
            Kind::Alu | Kind::Mul | Kind::Mla | Kind::Div | Kind::Other => {
                insn.int_dest = first_int.map_or(0, |r| 1 << r);
                if matches!(base, "umull" | "smull" | "umlal" | "smlal" | "smlald" | "smlsld" | "umaal") {
                    insn.int_dest |= ops.get(1).and_then(|o| int_reg(o)).map_or(0, |r| 1 << r);
                }
                insn.writes_pc = first_int == Some(15);
                insn.eval = evaluation(base, &ops, addr);
            }
            Kind::FpAlu => {
                // VMOV to core registers writes them; two core registers cost 2.
                let ints: Vec<u8> = ops.iter().filter_map(|o| int_reg(o)).collect();
                if base == "vmov" && ints.len() >= 2 {
                    insn.kind = Kind::FpMove2;
                }
                if base == "vmov" && first_int.is_some() {
                    for r in &ints {
                        insn.int_dest |= 1 << r;
                    }
                }
            }
            _ => {}
        }
        if insn.kind == Kind::Branch && matches!(base, "cbz" | "cbnz") {
            insn.conditional = true;
        }
        Some(insn)
    }

    pub(super) fn is_branch(&self) -> bool {
        matches!(self.kind, Kind::Branch | Kind::Table) || self.writes_pc
    }
}

pub(super) fn evaluation(base: &str, ops: &[&str], addr: u32) -> Eval {
    let reg = |i: usize| ops.get(i).and_then(|o| int_reg(o));
    let value = |i: usize| ops.get(i).and_then(|o| imm(o));
    let Some(rd) = reg(0) else { return Eval::None };
    match (base, ops.len()) {
        ("mov", 2) => match (reg(1), value(1)) {
            (Some(rm), _) => Eval::AddImm(rd, rm, 0),
            (_, Some(v)) => Eval::Const(rd, v as u32),
            _ => Eval::None,
        },
        ("movw", 2) => value(1).map_or(Eval::None, |v| Eval::Const(rd, v as u32)),
        ("movt", 2) => value(1).map_or(Eval::None, |v| Eval::Movt(rd, v as u32)),
        ("adr", 2) => value(1).map_or(Eval::None, |v| Eval::Const(rd, ((addr + 4) & !3).wrapping_add(v as u32))),
        ("add" | "addw" | "sub" | "subw", n) => {
            let minus = base.starts_with("sub");
            // `adds r6, #2` / `add r0, r1` (rd is also the first source) or three operands.
            let (rn, src) = if n == 2 { (rd, 1) } else { (reg(1).unwrap_or(u8::MAX), 2) };
            if rn == u8::MAX {
                return Eval::None;
            }
            if let Some(v) = value(src) {
                return Eval::AddImm(rd, rn, if minus { -v } else { v });
            }
            if let Some(rm) = reg(src) {
                let shift = ops.get(src + 1).and_then(|s| s.strip_prefix("lsl")).and_then(imm).unwrap_or(0);
                return Eval::AddReg(rd, rn, rm, shift as u32, minus);
            }
            Eval::None
        }
        _ => Eval::None,
    }
}
