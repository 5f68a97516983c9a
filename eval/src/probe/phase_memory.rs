//! A probe phase's memory, frame by frame: admission by the estimate, room made where the
//! allocator's cache and a frame would not fit together, and each fresh frame's peak against
//! its estimate.

use serde::{Deserialize, Serialize};

use models::Device;
use models::memory;

/// A phase's memory, frame by frame: admits a frame whose estimate fits the limit, first
/// handing the allocator's cached blocks back where they and the frame together would not
/// (blocks kept between frames of other sizes pile up: the ghost-particle GNS reached 24 GB
/// resident on a 23 GiB machine with every frame's own estimate under 16 GiB), and measures
/// each frame's peak against its estimate.
pub(super) struct PhaseMemory {
    /// Resident bytes at the phase's start, after a trim (CPU only: RSS says nothing of a GPU).
    baseline: Option<u64>,
    limit_gib: f64,
    skipped: usize,
    largest_skipped_gib: f64,
    check: MemoryCheck,
    /// The estimate of the frame admitted last, GiB.
    admitted_gib: Option<f64>,
    /// Whether the admitted frame starts with no cached blocks (the phase's first, or just
    /// after a trim): only then is its peak its own.
    fresh: bool,
    /// Whether a frame has run since the phase's start.
    ran: bool,
    /// Each admitted (scene, frame)'s estimate, GiB, for the profile's second pass over them.
    needs: std::collections::HashMap<(usize, usize), f64>,
    peak: u64,
}

impl PhaseMemory {
    pub(super) fn start(device: Device, limit_gib: f64) -> PhaseMemory {
        memory::trim_heap();
        let baseline = (device == Device::Cpu).then(memory::current_rss).flatten();
        PhaseMemory {
            baseline,
            limit_gib,
            skipped: 0,
            largest_skipped_gib: 0.0,
            check: MemoryCheck::default(),
            admitted_gib: None,
            fresh: true,
            ran: false,
            needs: Default::default(),
            peak: 0,
        }
    }

    /// Whether `frame`, prepared as `p`, fits by `estimate` (always, without one); counts it
    /// when not, and makes room for it and resets the peak when it does.
    pub(super) fn admits(
        &mut self,
        estimate: Option<&memory::MemoryEstimate>,
        p: &models::simulator::Prepared,
        frame: (usize, usize),
    ) -> bool {
        self.admitted_gib = None;
        if let Some(e) = estimate {
            let need = e.gib_at(p.nodes(), p.edges());
            if need > self.limit_gib {
                self.skipped += 1;
                self.largest_skipped_gib = self.largest_skipped_gib.max(need);
                return false;
            }
            self.needs.insert(frame, need);
            self.make_room(need);
            self.admitted_gib = Some(need);
        }
        memory::reset_peak();
        true
    }

    /// Before an admitted frame runs again (the profile): room for its estimate.
    pub(super) fn make_room_for(&mut self, frame: (usize, usize)) {
        if let Some(&need) = self.needs.get(&frame) {
            self.make_room(need);
        }
    }

    /// Hands the cached blocks back where the frame, reusing them as far as they go, would
    /// pass the limit. Trimming every frame instead re-faults each frame's pages: GNS's
    /// training steps took 1.7x as long.
    fn make_room(&mut self, need_gib: f64) {
        self.fresh = !self.ran;
        if self.held_gib() + (need_gib - memory::cached_free_gib()).max(0.0) > self.limit_gib {
            memory::trim_heap();
            self.check.trims += 1;
            self.fresh = true;
        }
    }

    /// Resident memory above the baseline now, GiB (the allocator's cached blocks included).
    fn held_gib(&self) -> f64 {
        let (Some(b), Some(now)) = (self.baseline, memory::current_rss()) else {
            return 0.0;
        };
        dataset::resources::gib(now.saturating_sub(b) as f64)
    }

    /// After an admitted frame: its peak above the baseline against its estimate, where the
    /// frame started fresh (else the peak can be the earlier frames' cached blocks').
    pub(super) fn after_frame(&mut self) {
        let (Some(b), Some(peak)) = (self.baseline, memory::peak_rss()) else {
            return;
        };
        let bytes = peak.saturating_sub(b);
        self.peak = self.peak.max(bytes);
        self.ran = true;
        if let Some(estimated) = self.admitted_gib.filter(|_| self.fresh) {
            let measured = dataset::resources::gib(bytes as f64);
            tracing::info!(measured, estimated, trims = self.check.trims, "frame's memory (GiB)");
            self.check.record(measured, estimated);
        }
    }

    pub(super) fn peak_mib(&self) -> Option<f64> {
        self.baseline.map(|_| self.peak as f64 / (1u64 << 20) as f64)
    }

    pub(super) fn note(&self, timed: usize) -> Option<String> {
        (self.skipped > 0).then(|| {
            format!(
                "{} of {} frames not timed: they would need up to {:.1} GiB, more than the {:.1} GiB available",
                self.skipped,
                self.skipped + timed,
                self.largest_skipped_gib,
                self.limit_gib
            )
        })
    }

    pub(super) fn check(&self) -> Option<MemoryCheck> {
        (self.check.frames > 0).then_some(self.check)
    }
}

/// How a phase's frames measured against the memory estimate that admitted them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct MemoryCheck {
    /// Frames compared: those with an estimate that started with no cached blocks.
    pub frames: usize,
    /// The frame whose measured peak was largest against its estimate: (measured, estimated)
    /// GiB, among frames estimated at 1 GiB or more (below, the fit's constant term dominates).
    pub worst: Option<(f64, f64)>,
    /// Times the allocator's cached blocks were handed back for a frame to fit.
    pub trims: usize,
}

impl MemoryCheck {
    /// Frames estimated under this are counted but not compared.
    const COMPARED_FROM_GIB: f64 = 1.0;

    pub(super) fn record(&mut self, measured_gib: f64, estimated_gib: f64) {
        self.frames += 1;
        if estimated_gib < Self::COMPARED_FROM_GIB {
            return;
        }
        let ratio = |(m, e): (f64, f64)| m / e;
        if self
            .worst
            .is_none_or(|w| ratio((measured_gib, estimated_gib)) > ratio(w))
        {
            self.worst = Some((measured_gib, estimated_gib));
        }
    }

    /// "largest frame against its estimate: 13.9 GiB measured, 12.4 estimated (1.12x), over 3
    /// frames; 3 heap trims", or None where no frame was compared.
    pub fn text(&self) -> Option<String> {
        let (m, e) = self.worst?;
        Some(format!(
            "largest frame against its estimate: {m:.1} GiB measured, {e:.1} estimated ({:.2}x), over {} frames; \
             {} heap trims",
            m / e,
            self.frames,
            self.trims
        ))
    }
}
