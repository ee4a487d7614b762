// flag_word.wgsl: the step's visibility flags of 32 landmarks as one mask, without subgroup
// operations (the twin of `flag_word_subgroups.wgsl`; the host joins one of the two before
// `tcm_steps.wgsl`). `wvis` holds the step's flags (0 or 1 per landmark), published.

// Thread 0: the flags of landmarks 32·word .. 32·word + 31 of the step as one mask (bit j for
// landmark 32·word + j).
fn visible_word(word: u32) -> u32 {
    var mask = 0u;
    let first = 32u * word;
    for (var j = 0u; j < 32u && first + j < NL; j = j + 1u) {
        mask = mask | (wvis[first + j] << j);
    }
    return mask;
}

// Every thread, in uniform control flow: the mask of `word`, uniform across the workgroup
// (thread 0 packs it, `workgroupUniformLoad` gives it to all).
fn flag_word(t: u32, word: u32) -> u32 {
    if (t == 0u) {
        wflag = visible_word(word);
    }
    return workgroupUniformLoad(&wflag);
}
