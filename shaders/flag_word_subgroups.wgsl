// flag_word_subgroups.wgsl: the step's visibility flags of 32 landmarks as one mask, with
// subgroup operations (adapters with `Features::SUBGROUP`; the twin of `flag_word.wgsl`,
// which the host joins instead elsewhere). The mask is the same integer either way: an OR of
// disjoint bits, in any order.

// Every thread, in uniform control flow: the mask of landmarks 32·word .. 32·word + 31 (bit
// j for landmark 32·word + j), uniform across the workgroup. In every subgroup, lane r of
// the `lanes` active ones packs bits r, r + lanes, ... (one bit a lane where subgroups have 32
// lanes), and `subgroupOr` joins them; no assumption on which threads share a subgroup. Thread
// 0 publishes its subgroup's word through `workgroupUniformLoad`.
fn flag_word(t: u32, word: u32) -> u32 {
    let lanes = subgroupAdd(1u);
    let rank = subgroupExclusiveAdd(1u);
    let first = 32u * word;
    var bits = 0u;
    for (var j = rank; j < 32u && first + j < NL; j = j + lanes) {
        bits = bits | (wvis[first + j] << j);
    }
    let mask = subgroupOr(bits);
    if (t == 0u) {
        wflag = mask;
    }
    return workgroupUniformLoad(&wflag);
}
