//! The adapter's `f32` arithmetic against the CPU's, operation by operation: why the GPU and
//! the CPU `f32` mirror (the same operations in the same order) can still differ.
//!
//! The rollout shaders use division and `sqrt` (the scalar chain's `1/s`, the range), and in
//! sampled mode `sin`, `cos` (the heading, Box-Muller), `log` (Box-Muller) and `atan2` (the
//! bearings). The CPU mirror uses IEEE division and `sqrt` (correctly rounded) and the
//! `sin`, `cos`, `ln`, `atan2` of `ceslam::math` (the `libm` crate, musl's, the same on every
//! CPU). Vulkan does not require the device's versions
//! to be correctly rounded (division 2.5 ulp; `sin`, `cos` an absolute 2⁻¹¹ on [−π, π]; `log`
//! 3 ulp outside [0.5, 2], an absolute 2⁻²¹ inside; `atan2` 4096 ulp), so a result may differ
//! from the mirror's in its last bits even where nothing is contracted. This test measures,
//! per operation on 65,536 inputs in the ranges the rollouts use (and `fma`, which the mirror
//! computes fused and WGSL may not), how many results differ from
//! the CPU's and by how many ulps at most, prints it, and checks the device against Vulkan's
//! bounds. `docs/PERFORMANCE.md` ("GPU against the CPU f32 mirror") records what lavapipe
//! gives and what it explains.

#![cfg(feature = "gpu")]

mod common;

use ceslam::eval::gpu::{GpuContext, GpuOptions};
use ceslam::math;

const N: usize = 65_536;

const SOURCE: &str = r#"
@group(0) @binding(0) var<storage, read> a: array<f32>;
@group(0) @binding(1) var<storage, read> b: array<f32>;
@group(0) @binding(2) var<storage, read_write> out: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    let n = arrayLength(&a);
    if (i >= n) {
        return;
    }
    let x = a[i];
    let y = b[i];
    out[i] = x / y;
    out[n + i] = 1.0 / y;
    out[2u * n + i] = sqrt(abs(x));
    out[3u * n + i] = sin(y);
    out[4u * n + i] = cos(y);
    out[5u * n + i] = log(abs(y) / 4.0);
    out[6u * n + i] = atan2(x, y);
    out[7u * n + i] = fma(x, y, 0.3 * x);
}
"#;

/// The operations in the order of the shader's outputs, with the CPU mirror's version and the
/// correctly rounded value (from `f64`, which for these functions and inputs rounds to the
/// nearest `f32` except in double-rounding cases too rare to matter here).
type Op = (&'static str, fn(f32, f32) -> f32, fn(f32, f32) -> f64);
const OPS: [Op; 8] = [
    ("x / y", |x, y| x / y, |x, y| f64::from(x) / f64::from(y)),
    ("1 / y", |_, y| 1.0 / y, |_, y| 1.0 / f64::from(y)),
    (
        "sqrt",
        |x, _| x.abs().sqrt(),
        |x, _| f64::from(x).abs().sqrt(),
    ),
    ("sin", |_, y| math::sin(y), |_, y| math::sin(f64::from(y))),
    ("cos", |_, y| math::cos(y), |_, y| math::cos(f64::from(y))),
    (
        "log",
        |_, y| math::ln(y.abs() / 4.0),
        |_, y| math::ln(f64::from(y.abs() / 4.0)),
    ),
    (
        "atan2",
        |x, y| math::atan2(x, y),
        |x, y| math::atan2(f64::from(x), f64::from(y)),
    ),
    (
        "fma",
        |x, y| x.mul_add(y, 0.3 * x),
        |x, y| f64::from(x).mul_add(f64::from(y), f64::from(0.3 * x)),
    ),
];

/// Distance in ulps between two finite `f32` of the same sign (or zero).
fn ulps(a: f32, b: f32) -> u32 {
    let key = |v: f32| {
        let bits = v.to_bits() as i32;
        if bits < 0 {
            i32::MIN - bits
        } else {
            bits
        }
    };
    key(a).abs_diff(key(b))
}

fn inputs() -> (Vec<f32>, Vec<f32>) {
    // A fixed linear congruential stream: x over ±[1e-3, 1e3] (ranges, products, innovation
    // variances), y over [−π, π] (headings, Box-Muller angles; |y|/4 in (0, 0.79] for `log`).
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((state >> 40) as f64) / (1u64 << 24) as f64
    };
    let mut a = Vec::with_capacity(N);
    let mut b = Vec::with_capacity(N);
    for _ in 0..N {
        let mag = math::powf(10f64, 6.0 * next() - 3.0);
        let sign = if next() < 0.5 { -1.0 } else { 1.0 };
        a.push((sign * mag) as f32);
        let y = (std::f64::consts::PI * (2.0 * next() - 1.0)) as f32;
        b.push(if y == 0.0 { 1.0 } else { y });
    }
    (a, b)
}

fn run_on_device(ctx: &GpuContext, a: &[f32], b: &[f32]) -> Vec<f32> {
    use wgpu::util::DeviceExt;
    let device = &ctx.device;
    let bytes = |v: &[f32]| -> Vec<u8> { v.iter().flat_map(|x| x.to_le_bytes()).collect() };
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("gpu_math"),
        source: wgpu::ShaderSource::Wgsl(SOURCE.into()),
    });
    let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some("gpu_math"),
        layout: None,
        module: &module,
        entry_point: Some("main"),
        compilation_options: Default::default(),
        cache: None,
    });
    let storage = |label, data: &[u8]| {
        device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents: data,
            usage: wgpu::BufferUsages::STORAGE,
        })
    };
    let (ba, bb) = (storage("a", &bytes(a)), storage("b", &bytes(b)));
    let size = (OPS.len() * N * 4) as u64;
    let out = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("out"),
        size,
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    });
    let read = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("read"),
        size,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let bind = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("gpu_math"),
        layout: &pipeline.get_bind_group_layout(0),
        entries: &[
            wgpu::BindGroupEntry {
                binding: 0,
                resource: ba.as_entire_binding(),
            },
            wgpu::BindGroupEntry {
                binding: 1,
                resource: bb.as_entire_binding(),
            },
            wgpu::BindGroupEntry {
                binding: 2,
                resource: out.as_entire_binding(),
            },
        ],
    });
    let mut encoder = device.create_command_encoder(&Default::default());
    {
        let mut pass = encoder.begin_compute_pass(&Default::default());
        pass.set_pipeline(&pipeline);
        pass.set_bind_group(0, &bind, &[]);
        pass.dispatch_workgroups((N / 64) as u32, 1, 1);
    }
    encoder.copy_buffer_to_buffer(&out, 0, &read, 0, size);
    ctx.queue.submit([encoder.finish()]);
    let slice = read.slice(..);
    slice.map_async(wgpu::MapMode::Read, |r| r.expect("map"));
    device
        .poll(wgpu::PollType::wait_indefinitely())
        .expect("device poll");
    let view = slice.get_mapped_range().expect("mapped range");
    view.chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

/// Per operation: results whose bits differ from the CPU's, the largest ulp distance from the
/// correctly rounded value on the device and on the CPU, and the device's largest absolute
/// error; checked against Vulkan's precision bounds.
#[test]
#[cfg_attr(skip_gpu_tests, ignore = "no GPU adapter found at build time")]
fn device_f32_operations_against_the_cpus() {
    let options = GpuOptions {
        allow_software: true,
        ..GpuOptions::default()
    };
    let ctx = match GpuContext::new(&options) {
        Ok(ctx) => ctx,
        Err(e) => {
            return common::skip_gpu("device_f32_operations_against_the_cpus", &e.report());
        }
    };
    println!("adapter: {}", ctx.describe());
    let (a, b) = inputs();
    let gpu = run_on_device(&ctx, &a, &b);
    for (k, (name, cpu, exact)) in OPS.iter().enumerate() {
        let (mut differ, mut gpu_ulps, mut cpu_ulps, mut gpu_abs) = (0usize, 0u32, 0u32, 0f64);
        for i in 0..N {
            let g = gpu[k * N + i];
            let c = cpu(a[i], b[i]);
            let e = exact(a[i], b[i]);
            let r = e as f32;
            assert!(
                g.is_finite() && c.is_finite(),
                "{name}({}, {}): {g} {c}",
                a[i],
                b[i]
            );
            differ += usize::from(g.to_bits() != c.to_bits());
            let (gu, cu) = (ulps(g, r), ulps(c, r));
            gpu_ulps = gpu_ulps.max(gu);
            cpu_ulps = cpu_ulps.max(cu);
            gpu_abs = gpu_abs.max((f64::from(g) - e).abs());
            // Vulkan's bounds (the SPIR-V environment's precision table).
            let allowed = match *name {
                "x / y" | "1 / y" => gu <= 3,
                // WGSL's `fma` may be computed unfused (Vulkan: "inherited from a·b + c").
                "fma" => {
                    gu <= 1
                        || (f64::from(g) - e).abs() <= 2f64.powi(-24) * f64::from(a[i]).abs() * 4.0
                }
                "sqrt" => gu <= 3,
                "sin" | "cos" => (f64::from(g) - e).abs() <= 2f64.powi(-11),
                "log" => {
                    let x = f64::from(b[i].abs() / 4.0);
                    if (0.5..=2.0).contains(&x) {
                        (f64::from(g) - e).abs() <= 2f64.powi(-21)
                    } else {
                        gu <= 3
                    }
                }
                _ => gu <= 4096,
            };
            assert!(
                allowed,
                "{name}({}, {}): device {g}, exact {e}: outside Vulkan's bound",
                a[i], b[i]
            );
        }
        println!(
            "{name:6}: {differ:5} of {N} differ from the CPU's bits; largest distance from the \
             correctly rounded value: device {gpu_ulps} ulp, CPU {cpu_ulps} ulp; device's largest |error| against f64 {gpu_abs:.2e}"
        );
        // IEEE division, sqrt and fma are correctly rounded on the CPU.
        if k < 3 || *name == "fma" {
            assert_eq!(cpu_ulps, 0, "{name}: the CPU's result is IEEE's");
        }
    }
}
