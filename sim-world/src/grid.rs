//! A uniform grid over the arena for the one spatial query sensing makes: which
//! robots may be within a distance `cell` of a point. It only narrows the
//! candidates (every robot the query must find is among them; the caller still
//! tests each one), so a reading never depends on whether the grid is used.

/// Robots binned by cell, rebuilt each tick (the buffers are reused).
#[derive(Debug, Clone, Default)]
pub struct NearGrid {
    /// Cells along a side.
    side: usize,
    /// A cell's width, at least the query distance.
    cell: f64,
    /// Where the arena's lower-left corner is.
    origin: f64,
    /// `start[c]..start[c + 1]` indexes `items` for cell `c` (row-major).
    start: Vec<u32>,
    /// Robot indices, by cell, in index order within a cell.
    items: Vec<u32>,
    /// Each robot's cell; `u32::MAX` for one left out (not finite).
    cell_of: Vec<u32>,
    /// The next free place of each cell in `items`, while binning.
    fill: Vec<u32>,
}

impl NearGrid {
    /// A grid over a square arena of side `arena` centred on the origin, for
    /// queries of distance `reach`; `None` where a query's 3 × 3 cells would
    /// cover the whole arena anyway (fewer than 4 cells a side), as in the
    /// study's 1 m arena, where scanning every robot is cheaper.
    pub fn new(arena: f64, reach: f64) -> Option<NearGrid> {
        if !(arena.is_finite() && reach.is_finite() && reach > 0.0) {
            return None;
        }
        // A hair wider than the reach, so that rounding in the cell of a point
        // can never put two points within reach more than one cell apart.
        let side = (arena / (reach * (1.0 + 1e-9))).floor();
        if side < 4.0 {
            return None;
        }
        // Beyond a few hundred cells a side the buffers outgrow any gain.
        let side = side.min(256.0) as usize;
        Some(NearGrid {
            side,
            cell: arena / side as f64,
            origin: -arena / 2.0,
            start: vec![0; side * side + 1],
            ..NearGrid::default()
        })
    }

    fn coord(&self, v: f64) -> usize {
        // Robots a contact pushed a little past a wall fall in the border
        // cell: cells are at least `reach` wide, so their neighbours stay
        // within the 3 × 3 cells around it.
        (((v - self.origin) / self.cell).floor().max(0.0) as usize).min(self.side - 1)
    }

    /// Bins `points` (robot `i` at `points[i]`; non-finite ones left out).
    pub fn build(&mut self, points: impl ExactSizeIterator<Item = [f64; 2]> + Clone) {
        let n = points.len();
        self.cell_of.clear();
        self.start.iter_mut().for_each(|s| *s = 0);
        for [x, y] in points {
            let c = if x.is_finite() && y.is_finite() {
                let c = self.coord(y) * self.side + self.coord(x);
                self.start[c + 1] += 1;
                c as u32
            } else {
                u32::MAX
            };
            self.cell_of.push(c);
        }
        for c in 0..self.side * self.side {
            self.start[c + 1] += self.start[c];
        }
        self.items.clear();
        self.items.resize(n, 0);
        self.fill.clear();
        self.fill
            .extend_from_slice(&self.start[..self.side * self.side]);
        for (i, &c) in self.cell_of.iter().enumerate() {
            if c != u32::MAX {
                let slot = &mut self.fill[c as usize];
                self.items[*slot as usize] = i as u32;
                *slot += 1;
            }
        }
    }

    /// Every robot binned within the 3 × 3 cells around `p`: a superset of those
    /// within `reach` of `p`, each once.
    pub fn candidates(&self, p: [f64; 2]) -> impl Iterator<Item = usize> + '_ {
        // A point that is nowhere has no neighbours: no rows, no columns.
        let (rows, cols) = if p[0].is_finite() && p[1].is_finite() {
            let (cx, cy) = (self.coord(p[0]), self.coord(p[1]));
            (
                cy.saturating_sub(1)..(cy + 2).min(self.side),
                cx.saturating_sub(1)..(cx + 2).min(self.side),
            )
        } else {
            (0..0, 0..0)
        };
        rows.flat_map(move |row| {
            let a = self.start[row * self.side + cols.start] as usize;
            let b = self.start[row * self.side + cols.end] as usize;
            self.items[a..b].iter().map(|&i| i as usize)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn candidates_hold_every_point_within_reach_once() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for (arena, reach, n) in [(4.0, 0.57, 64), (4.0, 0.99, 200), (10.0, 0.3, 500)] {
            let mut grid = NearGrid::new(arena, reach).expect("a grid");
            for _ in 0..50 {
                // Some a little past the walls, one nowhere.
                let mut pts: Vec<[f64; 2]> = (0..n)
                    .map(|_| {
                        let h = arena / 2.0 + 0.01;
                        [rng.random_range(-h..h), rng.random_range(-h..h)]
                    })
                    .collect();
                pts[0] = [f64::NAN, 0.0];
                grid.build(pts.iter().copied());
                for (i, p) in pts.iter().enumerate() {
                    let mut got: Vec<usize> = grid.candidates(*p).collect();
                    let len = got.len();
                    got.sort();
                    got.dedup();
                    assert_eq!(got.len(), len, "a candidate twice");
                    assert!(!got.contains(&0), "a point that is nowhere");
                    for (j, q) in pts.iter().enumerate() {
                        let d2 = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2);
                        if d2 <= reach * reach {
                            assert!(got.contains(&j), "{i} misses {j} at {}", d2.sqrt());
                        }
                    }
                    if i == 0 {
                        assert!(got.is_empty());
                    }
                }
                // Fewer candidates than points, or the grid is of no use.
                let mean = pts
                    .iter()
                    .map(|p| grid.candidates(*p).count())
                    .sum::<usize>() as f64
                    / n as f64;
                assert!(mean < 0.6 * n as f64, "{mean} of {n}");
            }
        }
    }

    #[test]
    fn no_grid_where_three_cells_cover_the_arena() {
        assert!(NearGrid::new(1.0, 0.57).is_none());
        assert!(NearGrid::new(2.0, 0.57).is_none());
        assert!(NearGrid::new(4.0, 0.57).is_some());
        assert!(NearGrid::new(4.0, 0.0).is_none());
        assert!(NearGrid::new(f64::NAN, 0.5).is_none());
    }
}
