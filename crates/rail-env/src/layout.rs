//! Maze layouts: the D4RL maze2d grids, parsing, and the wall geometry.

use crate::EnvError;
use serde::{Deserialize, Serialize};
use std::fmt;

/// D4RL `U_MAZE`; goal cell (1, 1).
pub const U_MAZE: &str = "\
#####
#GOO#
###O#
#OOO#
#####";

/// D4RL `MEDIUM_MAZE`; goal cell (6, 6).
pub const MEDIUM_MAZE: &str = "\
########
#OO##OO#
#OO#OOO#
##OOO###
#OO#OOO#
#O#OO#O#
#OOO#OG#
########";

/// D4RL `LARGE_MAZE`; goal cell (7, 9).
pub const LARGE_MAZE: &str = "\
############
#OOOO#OOOOO#
#O##O#O#O#O#
#OOOOOO#OOO#
#O####O###O#
#OO#O#OOOOO#
##O#O#O#O###
#OO#OOO#OGO#
############";

/// One grid cell.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Cell {
    /// `#`: a solid unit square.
    Wall,
    /// `O`: free space.
    Free,
    /// `G`: free space holding the goal.
    Goal,
}

/// A closed maze grid. Row index `i` is the world x axis, column index `j` the y axis, and
/// cell `(i, j)` is centred at `(x, y) = (i, j)` (see the crate docs).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MazeLayout {
    rows: usize,
    cols: usize,
    cells: Vec<Cell>,
}

/// An axis-aligned box `[min[0], max[0]] x [min[1], max[1]]` in world coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct WallBox {
    pub min: [f64; 2],
    pub max: [f64; 2],
}

impl WallBox {
    /// Squared Euclidean distance from `p` to the box (0 inside). Squared so that contact
    /// tests against a radius compare without a rounding square root.
    pub fn sq_distance(&self, p: [f64; 2]) -> f64 {
        let dx = (self.min[0] - p[0]).max(p[0] - self.max[0]).max(0.0);
        let dy = (self.min[1] - p[1]).max(p[1] - self.max[1]).max(0.0);
        dx * dx + dy * dy
    }
}

impl MazeLayout {
    /// Parses lines of `#` (wall), `O` (free) and `G` (goal, at most one). Blank lines and
    /// surrounding whitespace are ignored; rows must have equal length, every border cell
    /// must be a wall (a ball leaving the grid is then always in contact first), and at
    /// least one cell must be free.
    pub fn parse(text: &str) -> Result<Self, EnvError> {
        let mut rows: Vec<(usize, usize, Vec<Cell>)> = Vec::new(); // (line, indent, cells)
        let mut goal_seen = false;
        for (n, raw) in text.lines().enumerate() {
            let line = n + 1;
            let trimmed = raw.trim_start();
            let indent = raw.chars().count() - trimmed.chars().count();
            let trimmed = trimmed.trim_end();
            if trimmed.is_empty() {
                continue;
            }
            let mut row = Vec::with_capacity(trimmed.len());
            for (k, c) in trimmed.chars().enumerate() {
                let column = indent + k + 1;
                row.push(match c {
                    '#' => Cell::Wall,
                    'O' => Cell::Free,
                    'G' if goal_seen => return Err(EnvError::MultipleGoals { line, column }),
                    'G' => {
                        goal_seen = true;
                        Cell::Goal
                    }
                    found => return Err(EnvError::BadChar { line, column, found }),
                });
            }
            if let Some((_, _, first)) = rows.first() {
                if first.len() != row.len() {
                    let (expected, found) = (first.len(), row.len());
                    return Err(EnvError::Ragged { line, expected, found });
                }
            }
            rows.push((line, indent, row));
        }
        let (n_rows, n_cols) = match rows.first() {
            None => return Err(EnvError::Empty),
            Some((_, _, r)) => (rows.len(), r.len()),
        };
        for (i, (line, indent, row)) in rows.iter().enumerate() {
            for (j, cell) in row.iter().enumerate() {
                let border = i == 0 || j == 0 || i + 1 == n_rows || j + 1 == n_cols;
                if border && *cell != Cell::Wall {
                    return Err(EnvError::OpenBorder {
                        line: *line,
                        column: indent + j + 1,
                    });
                }
            }
        }
        let cells: Vec<Cell> = rows.into_iter().flat_map(|(_, _, r)| r).collect();
        if cells.iter().all(|c| *c == Cell::Wall) {
            return Err(EnvError::NoFreeCell);
        }
        Ok(Self {
            rows: n_rows,
            cols: n_cols,
            cells,
        })
    }

    /// D4RL `maze2d-umaze`.
    pub fn u_maze() -> Self {
        Self::parse(U_MAZE).expect("built-in layout")
    }

    /// D4RL `maze2d-medium`.
    pub fn medium() -> Self {
        Self::parse(MEDIUM_MAZE).expect("built-in layout")
    }

    /// D4RL `maze2d-large`.
    pub fn large() -> Self {
        Self::parse(LARGE_MAZE).expect("built-in layout")
    }

    /// A built-in layout by name: `"u"`, `"umaze"`, `"medium"` or `"large"` (ASCII case-insensitive).
    pub fn by_name(name: &str) -> Option<Self> {
        match name.to_ascii_lowercase().as_str() {
            "u" | "umaze" => Some(Self::u_maze()),
            "medium" => Some(Self::medium()),
            "large" => Some(Self::large()),
            _ => None,
        }
    }

    /// Number of rows (extent along x).
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Number of columns (extent along y).
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// The cell at `(i, j)`, `None` outside the grid.
    pub fn cell(&self, i: i64, j: i64) -> Option<Cell> {
        let (i, j) = (usize::try_from(i).ok()?, usize::try_from(j).ok()?);
        (i < self.rows && j < self.cols).then(|| self.cells[i * self.cols + j])
    }

    /// Whether `(i, j)` is a wall; everything outside the grid counts as wall, so callers
    /// can probe neighbours without bounds checks.
    pub fn is_wall(&self, i: i64, j: i64) -> bool {
        self.cell(i, j).is_none_or(|c| c == Cell::Wall)
    }

    /// The `G` cell, if the layout has one.
    pub fn goal_cell(&self) -> Option<(usize, usize)> {
        let k = self.cells.iter().position(|c| *c == Cell::Goal)?;
        Some((k / self.cols, k % self.cols))
    }

    /// All non-wall cells (`O` and `G`) in row-major order.
    pub fn free_cells(&self) -> Vec<(usize, usize)> {
        (0..self.rows)
            .flat_map(|i| (0..self.cols).map(move |j| (i, j)))
            .filter(|&(i, j)| self.cells[i * self.cols + j] != Cell::Wall)
            .collect()
    }

    /// One box per wall cell, inflated by `margin` on every side. Cells are not merged: the
    /// union is what matters for contact, and per-cell boxes keep the geometry obvious.
    pub fn wall_boxes(&self, margin: f64) -> Vec<WallBox> {
        (0..self.rows)
            .flat_map(|i| (0..self.cols).map(move |j| (i, j)))
            .filter(|&(i, j)| self.cells[i * self.cols + j] == Cell::Wall)
            .map(|(i, j)| cell_box(i as i64, j as i64, margin))
            .collect()
    }

    /// A shortest path of free cells from `from` to `to`, both included, moving between
    /// 4-neighbours (breadth-first search, moves tried in the order +x, -x, +y, -y, so the
    /// answer is deterministic); `None` when either cell is a wall or `to` is out of reach.
    pub fn shortest_path(&self, from: (usize, usize), to: (usize, usize)) -> Option<Vec<(usize, usize)>> {
        let wall = |c: (usize, usize)| self.is_wall(c.0 as i64, c.1 as i64);
        if wall(from) || wall(to) {
            return None;
        }
        let idx = |c: (usize, usize)| c.0 * self.cols + c.1;
        let mut parent: Vec<Option<(usize, usize)>> = vec![None; self.rows * self.cols];
        parent[idx(from)] = Some(from);
        let mut queue = std::collections::VecDeque::from([from]);
        while let Some(c) = queue.pop_front() {
            if c == to {
                let mut path = vec![to];
                while *path.last().expect("non-empty") != from {
                    let p = parent[idx(*path.last().expect("non-empty"))].expect("visited cells have parents");
                    path.push(p);
                }
                path.reverse();
                return Some(path);
            }
            for (di, dj) in [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)] {
                let (i, j) = (c.0 as i64 + di, c.1 as i64 + dj);
                if self.is_wall(i, j) {
                    continue;
                }
                let n = (i as usize, j as usize);
                if parent[idx(n)].is_none() {
                    parent[idx(n)] = Some(c);
                    queue.push_back(n);
                }
            }
        }
        None
    }

    /// The free cell whose centre is nearest to `pos` (the containing cell when it is free;
    /// ties to the first in row-major order).
    pub fn nearest_free_cell(&self, pos: [f64; 2]) -> (usize, usize) {
        let (i, j) = Self::cell_of(pos);
        if !self.is_wall(i, j) {
            return (i as usize, j as usize);
        }
        let d2 = |&(i, j): &(usize, usize)| {
            let c = Self::cell_center(i, j);
            (c[0] - pos[0]).powi(2) + (c[1] - pos[1]).powi(2)
        };
        self.free_cells()
            .into_iter()
            .min_by(|a, b| d2(a).total_cmp(&d2(b)))
            .expect("a layout has a free cell")
    }

    /// World position of the centre of cell `(i, j)`: exactly `(i, j)`.
    pub fn cell_center(i: usize, j: usize) -> [f64; 2] {
        [i as f64, j as f64]
    }

    /// The cell whose square contains `pos` (nearest centre; may lie outside the grid).
    pub fn cell_of(pos: [f64; 2]) -> (i64, i64) {
        (pos[0].round() as i64, pos[1].round() as i64)
    }

    /// The evaluation's episode step limit, the RAIL paper's rather than D4RL's: U 300, medium
    /// 1000, large 2000, other layouts 2000. The paper does not print its limit, but its Tables
    /// I-II report mean horizons of successful episodes above D4RL's limits (backup planner 691
    /// steps on medium, 921 on large; D4RL: 600 and 800), and the authors' evaluation rolls out
    /// 1000-2000 steps (../shared/specs/environments.md); medium gets the lower end, large the
    /// upper. The paper does not evaluate the U-maze, which keeps D4RL's 300.
    /// [`d4rl_max_steps`](Self::d4rl_max_steps) has D4RL's limits.
    pub fn default_max_steps(&self) -> usize {
        if *self == Self::u_maze() {
            300
        } else if *self == Self::medium() {
            1000
        } else {
            2000
        }
    }

    /// D4RL maze2d's episode limit (v1): 300 (U), 600 (medium), 800 (large); other layouts
    /// get 800. The demonstrator's segments are cut at it ([`crate::demos`]).
    pub fn d4rl_max_steps(&self) -> usize {
        if *self == Self::u_maze() {
            300
        } else if *self == Self::medium() {
            600
        } else {
            800
        }
    }
}

/// The square of cell `(i, j)` inflated by `margin`.
pub(crate) fn cell_box(i: i64, j: i64, margin: f64) -> WallBox {
    let (x, y) = (i as f64, j as f64);
    WallBox {
        min: [x - 0.5 - margin, y - 0.5 - margin],
        max: [x + 0.5 + margin, y + 0.5 + margin],
    }
}

/// Renders the layout in the text form [`MazeLayout::parse`] reads.
impl fmt::Display for MazeLayout {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, row) in self.cells.chunks(self.cols).enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            for c in row {
                f.write_str(match c {
                    Cell::Wall => "#",
                    Cell::Free => "O",
                    Cell::Goal => "G",
                })?;
            }
        }
        Ok(())
    }
}
