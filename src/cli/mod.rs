//! The subcommands of the `ceslam` binary, one file each.

pub mod bench;
pub mod plot;
pub mod run;
pub mod shader_report;
pub mod study;

/// `ceslam adapters`: every adapter wgpu finds, as the GPU evaluator sees it.
pub fn adapters() {
    let list = ceslam::eval::gpu::list_adapters();
    if list.is_empty() {
        println!(
            "no GPU adapters found (WGPU_BACKEND={})",
            std::env::var("WGPU_BACKEND").unwrap_or_else(|_| "unset".into())
        );
    }
    for (i, a) in list.iter().enumerate() {
        println!("adapter {i}:\n{a}");
    }
}
