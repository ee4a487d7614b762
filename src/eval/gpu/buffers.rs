//! The evaluator's device buffers ([`Buffers`]), each growing on demand ([`Grow`]), and their
//! bind group, rebuilt when a bound buffer was replaced.

use super::abi::CHUNK_BYTES;

/// A buffer that grows on demand.
pub(super) struct Grow {
    pub(super) buffer: wgpu::Buffer,
    usage: wgpu::BufferUsages,
    label: &'static str,
    /// Times the buffer was replaced (a bind group over the old one is stale).
    generation: u64,
}

impl Grow {
    pub(super) fn new(
        device: &wgpu::Device,
        label: &'static str,
        usage: wgpu::BufferUsages,
    ) -> Self {
        Grow {
            buffer: device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: 256,
                usage,
                mapped_at_creation: false,
            }),
            usage,
            label,
            generation: 0,
        }
    }

    /// Makes room for `bytes`; true if the buffer was replaced.
    pub(super) fn ensure(&mut self, device: &wgpu::Device, bytes: u64) -> bool {
        let bytes = bytes.max(16).div_ceil(16) * 16;
        if self.buffer.size() >= bytes {
            return false;
        }
        self.buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(self.label),
            size: bytes,
            usage: self.usage,
            mapped_at_creation: false,
        });
        self.generation += 1;
        true
    }
}

/// The buffers of the evaluator, bound as [`super::BINDINGS`] says (`tables` twice: as `f32`
/// and as `vec4<f32>`).
pub(super) struct Buffers {
    /// One `Sector` per part of the current dispatch.
    pub(super) sectors: Grow,
    /// One `Chunk` descriptor per dispatch, at dynamic offsets.
    pub(super) chunks: Grow,
    /// The sector problems' tables.
    pub(super) tables: Grow,
    /// The batch's candidates.
    pub(super) eta: Grow,
    /// Per-candidate sums.
    pub(super) cand: Grow,
    /// The state slots of a state batch.
    pub(super) state: Grow,
    /// The batch's costs.
    pub(super) costs: Grow,
    /// CVaR: the batch's terminal costs, one per rollout.
    pub(super) terminals: Grow,
    /// Mapped for reading results back (not bound).
    pub(super) readback: Grow,
    /// The bind group and the buffers' generation it was built for.
    bind_group: Option<(u64, wgpu::BindGroup)>,
}

impl Buffers {
    pub(super) fn new(device: &wgpu::Device) -> Self {
        let rw = wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_DST
            | wgpu::BufferUsages::COPY_SRC;
        Buffers {
            sectors: Grow::new(device, "sectors", rw),
            chunks: Grow::new(
                device,
                "chunks",
                wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            ),
            tables: Grow::new(device, "tables", rw),
            eta: Grow::new(device, "eta", rw),
            cand: Grow::new(device, "cand", rw),
            state: Grow::new(device, "state", rw),
            costs: Grow::new(device, "costs", rw),
            terminals: Grow::new(device, "terminals", rw),
            readback: Grow::new(
                device,
                "readback",
                wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            ),
            bind_group: None,
        }
    }

    /// The sum of the bound buffers' generations.
    fn generation(&self) -> u64 {
        [
            &self.sectors,
            &self.chunks,
            &self.tables,
            &self.eta,
            &self.cand,
            &self.state,
            &self.costs,
            &self.terminals,
        ]
        .iter()
        .map(|g| g.generation)
        .sum()
    }

    /// The bind group over the buffers as they are now (rebuilt if one was replaced).
    pub(super) fn bind_group(
        &mut self,
        device: &wgpu::Device,
        layout: &wgpu::BindGroupLayout,
    ) -> &wgpu::BindGroup {
        let generation = self.generation();
        if self
            .bind_group
            .as_ref()
            .is_none_or(|(g, _)| *g != generation)
        {
            fn entire(g: &Grow) -> wgpu::BindingResource<'_> {
                g.buffer.as_entire_binding()
            }
            let bg = device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("rollout bind group"),
                layout,
                entries: &[
                    wgpu::BindGroupEntry {
                        binding: 0,
                        resource: entire(&self.sectors),
                    },
                    wgpu::BindGroupEntry {
                        binding: 1,
                        resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                            buffer: &self.chunks.buffer,
                            offset: 0,
                            size: wgpu::BufferSize::new(CHUNK_BYTES),
                        }),
                    },
                    wgpu::BindGroupEntry {
                        binding: 2,
                        resource: entire(&self.tables),
                    },
                    wgpu::BindGroupEntry {
                        binding: 3,
                        resource: entire(&self.eta),
                    },
                    wgpu::BindGroupEntry {
                        binding: 4,
                        resource: entire(&self.cand),
                    },
                    wgpu::BindGroupEntry {
                        binding: 5,
                        resource: entire(&self.state),
                    },
                    wgpu::BindGroupEntry {
                        binding: 6,
                        resource: entire(&self.costs),
                    },
                    wgpu::BindGroupEntry {
                        binding: 7,
                        resource: entire(&self.terminals),
                    },
                    wgpu::BindGroupEntry {
                        binding: 8,
                        resource: entire(&self.tables),
                    },
                ],
            });
            self.bind_group = Some((generation, bg));
        }
        &self.bind_group.as_ref().expect("just built").1
    }

    /// The bind group last built by [`Buffers::bind_group`].
    pub(super) fn current_bind_group(&self) -> &wgpu::BindGroup {
        &self.bind_group.as_ref().expect("bind group built").1
    }
}
