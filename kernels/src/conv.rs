//! The geometry of a 2-D convolution (square maps, square kernel): the one description that the
//! runtime's im2col and the trainer's convolution and transposed convolution layers index by.
//! A transposed convolution is described by the convolution it is the adjoint of
//! ([`ConvDims::of_transposed`]).

/// Shape of one convolution: input `(channels, side, side)`, `out` output channels, square
/// kernel, stride, padding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvDims {
    pub channels: usize,
    pub side: usize,
    pub out: usize,
    pub kernel: usize,
    pub stride: usize,
    pub padding: usize,
}

impl ConvDims {
    /// The convolution whose adjoint is the transposed convolution from `(channels, side,
    /// side)` to `out` channels: it maps `(out, s', s')` to `(channels, side, side)`, with
    /// `s' = (side - 1) · stride + kernel - 2 · padding` (no output padding), so its
    /// [`out_side`](Self::out_side) is `side` again.
    pub fn of_transposed(
        channels: usize,
        side: usize,
        out: usize,
        kernel: usize,
        stride: usize,
        padding: usize,
    ) -> ConvDims {
        ConvDims {
            channels: out,
            side: (side - 1) * stride + kernel - 2 * padding,
            out: channels,
            kernel,
            stride,
            padding,
        }
    }

    /// Side of the output map (the config guarantees the kernel fits).
    pub fn out_side(&self) -> usize {
        (self.side + 2 * self.padding - self.kernel) / self.stride + 1
    }

    /// Output cells of one channel: `out_side²`.
    pub fn cells(&self) -> usize {
        self.out_side() * self.out_side()
    }

    /// Values of one input map `(channels, side, side)`.
    pub fn plane(&self) -> usize {
        self.channels * self.side * self.side
    }

    /// Rows of the im2col matrix, the values of one output cell's receptive field: one per
    /// (channel, kernel row, kernel column).
    pub fn patch(&self) -> usize {
        self.channels * self.kernel * self.kernel
    }

    /// Side of one stride phase of the input (its pixels `stride` apart):
    /// `ceil(side / stride)`.
    pub fn phase_side(&self) -> usize {
        self.side.div_ceil(self.stride)
    }

    /// Side of one stride phase of the zero-padded input: `ceil((side + 2p) / stride)`.
    pub fn padded_phase_side(&self) -> usize {
        (self.side + 2 * self.padding).div_ceil(self.stride)
    }

    /// The input columns that column phase `px` holds (`x0`, `x0 + stride`, ...): the first
    /// one `x0`, its place `q0` in a phase row and how many there are, `n` (0 for none).
    pub fn phase_columns(&self, px: usize) -> (usize, usize, usize) {
        let (s, p) = (self.stride, self.padding);
        let x0 = (px + s - p % s) % s;
        match self.side.checked_sub(x0) {
            Some(cols @ 1..) => (x0, (x0 + p) / s, cols.div_ceil(s)),
            _ => (x0, 0, 0),
        }
    }

    /// The output cells `o` whose tap `tap` reads the input, not the padding
    /// (`0 <= o · stride + tap - padding < side`), as `first..end` along one axis.
    pub fn inside(&self, tap: usize) -> (usize, usize) {
        let (s, p, n, o) = (self.stride, self.padding, self.side, self.out_side());
        let first = p.saturating_sub(tap).div_ceil(s).min(o);
        let end = if n + p > tap {
            ((n + p - tap - 1) / s + 1).min(o)
        } else {
            0
        };
        (first, end.max(first))
    }
}

#[cfg(test)]
mod tests {
    use super::ConvDims;

    const D: ConvDims = ConvDims {
        channels: 2,
        side: 7,
        out: 3,
        kernel: 3,
        stride: 2,
        padding: 1,
    };

    #[test]
    fn a_transposed_convolutions_adjoint_maps_back_to_its_input_side() {
        for (side, k, s, p) in [(4, 4, 2, 1), (5, 3, 1, 1), (3, 4, 2, 0), (1, 3, 2, 1)] {
            let d = ConvDims::of_transposed(4, side, 3, k, s, p);
            assert_eq!((d.channels, d.out, d.out_side()), (3, 4, side));
        }
    }

    #[test]
    fn the_taps_inside_are_those_that_read_a_pixel() {
        for tap in 0..D.kernel {
            let (first, end) = D.inside(tap);
            for o in 0..D.out_side() {
                let at = (o * D.stride + tap) as isize - D.padding as isize;
                let reads = (0..D.side as isize).contains(&at);
                assert_eq!(reads, (first..end).contains(&o), "tap {tap}, cell {o}");
            }
        }
    }

    #[test]
    fn sizes_of_a_strided_convolution() {
        assert_eq!(
            (D.out_side(), D.cells(), D.plane(), D.patch()),
            (4, 16, 98, 18)
        );
        assert_eq!((D.phase_side(), D.padded_phase_side()), (4, 5));
    }
}
