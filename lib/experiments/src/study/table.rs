//! Result tables: every cell keeps its per-seed values; the report shows mean ± std, the relative
//! gain over the table's baseline row and whether the difference is within noise.

use serde::{Deserialize, Serialize};

/// Values of one cell over seeds.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    /// One value per seed, in seed order.
    pub values: Vec<f64>,
}

impl Cell {
    /// Mean over seeds (NaN when empty).
    pub fn mean(&self) -> f64 {
        if self.values.is_empty() {
            return f64::NAN;
        }
        self.values.iter().sum::<f64>() / self.values.len() as f64
    }

    /// Sample standard deviation over seeds (0 for one value).
    pub fn std(&self) -> f64 {
        let n = self.values.len();
        if n < 2 {
            return 0.0;
        }
        let m = self.mean();
        (self.values.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
    }
}

/// How a metric improves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Better {
    /// Errors, miss rates.
    Lower,
    /// mAP, MOTA.
    Higher,
}

/// A table of the report: rows are methods, columns metrics (or metric x label share).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Table {
    /// Caption.
    pub title: String,
    /// Column names.
    pub columns: Vec<String>,
    /// Direction of each column.
    pub better: Vec<Better>,
    /// Row names.
    pub rows: Vec<String>,
    /// `cells[row][col]`.
    pub cells: Vec<Vec<Cell>>,
    /// Row the gains are relative to.
    pub baseline: Option<usize>,
}

/// A difference is within noise when smaller than twice the standard deviation of the
/// difference of two independent means over seeds, `2 * sqrt(std_a^2 + std_b^2)`.
pub fn within_noise(a: &Cell, b: &Cell) -> bool {
    (a.mean() - b.mean()).abs() < 2.0 * (a.std().powi(2) + b.std().powi(2)).sqrt()
}

/// Relative gain of `value` over `base` in percent, positive when better.
pub fn gain_percent(value: f64, base: f64, better: Better) -> f64 {
    let g = (value - base) / base.abs() * 100.0;
    match better {
        Better::Lower => -g,
        Better::Higher => g,
    }
}

impl Table {
    /// An empty table.
    pub fn new(title: &str, columns: &[(&str, Better)], baseline: Option<usize>) -> Self {
        Self {
            title: title.into(),
            columns: columns.iter().map(|(c, _)| c.to_string()).collect(),
            better: columns.iter().map(|(_, b)| *b).collect(),
            rows: Vec::new(),
            cells: Vec::new(),
            baseline,
        }
    }

    /// Adds one seed's values for a row (created on first use), in column order.
    pub fn push(&mut self, row: &str, values: &[f64]) {
        let i = match self.rows.iter().position(|r| r == row) {
            Some(i) => i,
            None => {
                self.rows.push(row.to_string());
                self.cells.push(vec![Cell::default(); self.columns.len()]);
                self.rows.len() - 1
            }
        };
        if let Some(cells) = self.cells.get_mut(i) {
            for (c, v) in cells.iter_mut().zip(values) {
                c.values.push(*v);
            }
        }
    }

    /// Appends every value of `other`'s rows to the rows of the same names (another seed's
    /// values for the same table).
    pub fn absorb(&mut self, other: &Table) {
        for (row, cells) in other.rows.iter().zip(&other.cells) {
            let n = cells.iter().map(|c| c.values.len()).max().unwrap_or(0);
            for k in 0..n {
                let values: Vec<f64> = cells
                    .iter()
                    .map(|c| c.values.get(k).copied().unwrap_or(f64::NAN))
                    .collect();
                self.push(row, &values);
            }
        }
    }

    /// The cell at (row, column) by name.
    pub fn cell(&self, row: &str, column: &str) -> Option<&Cell> {
        let r = self.rows.iter().position(|x| x == row)?;
        let c = self.columns.iter().position(|x| x == column)?;
        self.cells.get(r)?.get(c)
    }

    /// The text of cell (`row`, `col`): mean ± std, and the gain over the baseline row (with
    /// `~noise` when within noise) where there is one. Markdown and HTML both show this.
    pub fn cell_text(&self, row: usize, col: usize) -> Option<(String, Option<String>)> {
        let c = self.cells.get(row)?.get(col)?;
        let value = format!("{:.3} ± {:.3}", c.mean(), c.std());
        let base = self
            .baseline
            .filter(|&b| b != row)
            .and_then(|b| self.cells.get(b))
            .and_then(|b| b.get(col));
        let gain = match (base, self.better.get(col)) {
            (Some(b), Some(better)) if b.mean().is_finite() && b.mean() != 0.0 => {
                let g = gain_percent(c.mean(), b.mean(), *better);
                let noise = if within_noise(c, b) { " ~noise" } else { "" };
                Some(format!("({g:+.1}%{noise})"))
            }
            _ => None,
        };
        Some((value, gain))
    }

    /// What the numbers are (seeds, the baseline, the noise rule), in Markdown (code spans in
    /// backticks).
    pub fn footnote(&self) -> String {
        format!(
            "mean ± std over {} seeds{}; `~noise`: |difference| < 2·sqrt(std₁² + std₂²).",
            self.cells
                .first()
                .and_then(|r| r.first())
                .map_or(0, |c| c.values.len()),
            match self.baseline.and_then(|b| self.rows.get(b)) {
                Some(b) => format!("; gains in % relative to `{b}`, positive = better"),
                None => String::new(),
            }
        )
    }

    /// Markdown: mean ± std per cell, then the gain over the baseline with `~` when within noise.
    pub fn markdown(&self) -> String {
        let mut s = format!("### {}\n\n| |", self.title);
        for c in &self.columns {
            s += &format!(" {c} |");
        }
        s += "\n|---|";
        s += &"---|".repeat(self.columns.len());
        s += "\n";
        for (ri, name) in self.rows.iter().enumerate() {
            s += &format!("| {name} |");
            for ci in 0..self.columns.len() {
                if let Some((value, gain)) = self.cell_text(ri, ci) {
                    s += &format!(" {value}");
                    if let Some(g) = gain {
                        s += &format!(" {g}");
                    }
                }
                s += " |";
            }
            s += "\n";
        }
        s += &format!("\n{}\n", self.footnote());
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn absorbing_per_seed_tables_equals_pushing_in_seed_order() {
        let cols = [("a", Better::Lower), ("b", Better::Higher)];
        let mut sequential = Table::new("t", &cols, Some(0));
        let mut merged = Table::new("t", &cols, Some(0));
        for seed in 0..3 {
            let mut one = Table::new("t", &cols, Some(0));
            for (row, v) in [("x", 1.0), ("y", 2.0)] {
                // Seed 1 pushes its rows in the other order: rows keep first-seen order.
                let (row, v) = if seed == 1 && row == "x" {
                    ("y", 2.0)
                } else if seed == 1 {
                    ("x", 1.0)
                } else {
                    (row, v)
                };
                let values = [v + seed as f64, -v];
                sequential.push(row, &values);
                one.push(row, &values);
            }
            merged.absorb(&one);
        }
        assert_eq!(merged, sequential);
        assert_eq!(merged.cell("x", "a").unwrap().values, vec![1.0, 2.0, 3.0]);
    }

    #[test]
    fn stats_gain_and_noise() {
        let a = Cell {
            values: vec![1.0, 2.0, 3.0],
        };
        assert_eq!(a.mean(), 2.0);
        assert!((a.std() - 1.0).abs() < 1e-12);
        let b = Cell {
            values: vec![1.5, 2.5, 3.5],
        };
        assert!(within_noise(&a, &b));
        let c = Cell {
            values: vec![10.0, 10.1, 9.9],
        };
        assert!(!within_noise(&a, &c));
        assert!((gain_percent(1.5, 2.0, Better::Lower) - 25.0).abs() < 1e-12);
        assert!((gain_percent(0.3, 0.2, Better::Higher) - 50.0).abs() < 1e-9);
        let mut t = Table::new("t", &[("minADE", Better::Lower)], Some(0));
        for v in [2.0, 2.2, 1.8] {
            t.push("scratch", &[v]);
        }
        for v in [1.0, 1.1, 0.9] {
            t.push("ppt", &[v]);
        }
        let md = t.markdown();
        assert!(md.contains("| ppt | 1.000 ± 0.100 (+50.0%) |"), "{md}");
    }
}
