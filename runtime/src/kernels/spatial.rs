//! Image-plane helpers: CoordConv channels and the spatial-softmax head.

use super::activations::softmax_rows;
use super::Isa;

/// Coordinate of pixel `i` of `side`, linear from -1 (first) to 1 (last), as `linspace(-1, 1)`.
pub fn grid_coord(i: usize, side: usize) -> f32 {
    if side < 2 {
        return 0.0;
    }
    -1.0 + 2.0 * i as f32 / (side - 1) as f32
}

/// `out (2, side, side)`: the x coordinate of each column, then the y coordinate of each row.
pub fn coord_channels(out: &mut [f32], side: usize) {
    let (xs, ys) = out[..2 * side * side].split_at_mut(side * side);
    for (r, (xr, yr)) in xs
        .chunks_exact_mut(side)
        .zip(ys.chunks_exact_mut(side))
        .enumerate()
    {
        for (c, (x, y)) in xr.iter_mut().zip(yr.iter_mut()).enumerate() {
            *x = grid_coord(c, side);
            *y = grid_coord(r, side);
        }
    }
}

/// `out (2·channels,)` = per channel, the expected (x, y) under the softmax of its map.
///
/// `maps (channels, side, side)` is turned into those softmax maps in place.
pub fn spatial_softmax(isa: Isa, out: &mut [f32], maps: &mut [f32], channels: usize, side: usize) {
    let n = side * side;
    softmax_rows(isa, &mut maps[..channels * n], n, 1.0);
    for (c, map) in maps[..channels * n].chunks_exact(n).enumerate() {
        // E[x] = Σ_col x(col) · (column sum), E[y] = Σ_row y(row) · (row sum): one coordinate
        // (a division) per column and per row, not two per pixel
        let (mut ex, mut ey) = (0.0, 0.0);
        for i in 0..side {
            let column: f32 = map[i..].iter().step_by(side).sum();
            let row: f32 = map[i * side..(i + 1) * side].iter().sum();
            let g = grid_coord(i, side);
            ex += g * column;
            ey += g * row;
        }
        out[2 * c] = ex;
        out[2 * c + 1] = ey;
    }
}
