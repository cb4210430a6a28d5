//! The paper's accuracies (spec §7, Tables I and II), keyed by what a preset is (its task set
//! and its layout), and the order of the tables' rows and columns.

use mmvae_runtime::Mixing;
use mmvae_sim::presets::{Complexity, Layout, Preset, Variability};
use mmvae_sim::scene::Task;
use mmvae_trainer::loss::Recon;

/// Table I's columns: a task set each, with its heading.
pub const TABLE1_COLUMNS: [(&[Task], &str); 6] = [
    (&[Task::Reach], "reach"),
    (&[Task::MoveLeft], "move left"),
    (&[Task::MoveRight], "move right"),
    (&[Task::Lift], "lift"),
    (&[Task::MoveRight, Task::Lift], "2 actions"),
    (&[Task::MoveRight, Task::MoveLeft, Task::Lift], "3 actions"),
];
/// Table I's rows: the scene complexities.
pub const TABLE1_ROWS: [(Complexity, &str); 4] = [
    (Complexity::Fixed, "1 fixed"),
    (Complexity::Random, "1 random"),
    (Complexity::Distractors(1), "+1 distractor"),
    (Complexity::Distractors(2), "+2 distractors"),
];
/// Table II's rows: the drawer tasks by length.
pub const TABLE2_ROWS: [(Task, &str); 4] = [
    (Task::Reach, "reach"),
    (Task::ReachLift, "reach+lift"),
    (Task::ReachLiftInsert, "+insert"),
    (Task::ReachLiftInsertClose, "+close"),
];
/// Table II's columns: the position variabilities.
pub const TABLE2_COLUMNS: [(Variability, &str); 3] = [
    (Variability::Var1, "Var. 1"),
    (Variability::Var2, "Var. 2"),
    (Variability::Var3, "Var. 3"),
];

/// The preset with these tasks and this layout, if there is one.
pub fn preset(tasks: &[Task], layout: Layout) -> Option<Preset> {
    Preset::all().find(|p| p.tasks() == tasks && p.layout() == layout)
}

/// Table I (MSE, sigma-VAE) in column order, for one row and mixing.
fn table1(row: Complexity, m: Mixing) -> Option<([u8; 6], [u8; 6])> {
    use Complexity::*;
    use Mixing::*;
    Some(match (row, m) {
        (Fixed, Mvae) => ([100, 100, 100, 100, 59, 28], [100, 100, 100, 100, 67, 30]),
        (Fixed, Mmvae) => ([100, 100, 100, 100, 100, 67], [100; 6]),
        (Fixed, Mopoe) => ([100, 100, 100, 100, 66, 12], [100, 100, 100, 100, 67, 22]),
        (Random, Mvae) => ([67, 50, 51, 39, 22, 18], [97, 67, 63, 54, 28, 20]),
        (Random, Mmvae) => ([7, 5, 1, 4, 4, 1], [35, 13, 5, 9, 4, 6]),
        (Random, Mopoe) => ([5, 11, 8, 2, 4, 10], [60, 11, 17, 10, 15, 21]),
        (Distractors(1), Mvae) => ([21, 19, 21, 10, 16, 12], [32, 21, 23, 14, 19, 12]),
        (Distractors(1), Mmvae) => ([5, 2, 6, 3, 3, 1], [7, 6, 6, 4, 4, 3]),
        (Distractors(1), Mopoe) => ([10, 10, 8, 2, 4, 6], [21, 12, 15, 4, 6, 6]),
        (Distractors(2), Mvae) => ([15, 15, 11, 4, 10, 6], [20, 16, 14, 6, 10, 7]),
        (Distractors(2), Mmvae) => ([0, 0, 1, 0, 1, 4], [6, 5, 2, 1, 4, 5]),
        (Distractors(2), Mopoe) => ([8, 8, 6, 1, 3, 3], [9, 10, 10, 3, 7, 3]),
        _ => return None,
    })
}

/// Table II (sigma-VAE only; MVAE and MMVAE), Var. 1-3, for one row (index into TABLE2_ROWS).
fn table2(row: usize, m: Mixing) -> Option<[u8; 3]> {
    let mvae = [[100, 97, 92], [72, 54, 50], [58, 45, 37], [16, 14, 13]];
    let mmvae = [[69, 67, 64], [52, 39, 25], [39, 12, 11], [1, 0, 0]];
    match m {
        Mixing::Mvae => mvae.get(row).copied(),
        Mixing::Mmvae => mmvae.get(row).copied(),
        Mixing::Mopoe => None,
    }
}

/// The paper's accuracy (%) for a preset, mixing and loss, where the paper reports one.
pub fn accuracy(preset: &Preset, m: Mixing, r: Recon) -> Option<u8> {
    tabulated(preset.tasks(), preset.layout(), m, r)
}

/// The paper's accuracy (%) for a task set and layout, where the paper reports one.
fn tabulated(tasks: &[Task], layout: Layout, m: Mixing, r: Recon) -> Option<u8> {
    match layout {
        Layout::Tabletop(row) => {
            let col = TABLE1_COLUMNS.iter().position(|(t, _)| *t == tasks)?;
            let (mse, sigma) = table1(row, m)?;
            Some(if r == Recon::Mse {
                mse[col]
            } else {
                sigma[col]
            })
        }
        Layout::Drawer(v) => {
            let row = TABLE2_ROWS.iter().position(|(task, _)| tasks == [*task])?;
            let col = TABLE2_COLUMNS.iter().position(|(c, _)| *c == v)?;
            (r == Recon::Sigma)
                .then(|| table2(row, m))
                .flatten()
                .map(|x| x[col])
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn named(name: &str, m: Mixing, r: Recon) -> Option<u8> {
        accuracy(&Preset::from_name(name).unwrap(), m, r)
    }

    #[test]
    fn paper_numbers_are_looked_up_by_task_set_layout_mixing_and_loss() {
        assert_eq!(named("reach-random", Mixing::Mvae, Recon::Sigma), Some(97));
        assert_eq!(named("reach-random", Mixing::Mvae, Recon::Mse), Some(67));
        assert_eq!(
            named("right-left-lift-fixed", Mixing::Mmvae, Recon::Sigma),
            Some(100)
        );
        assert_eq!(
            named("right-lift-fixed", Mixing::Mvae, Recon::Mse),
            Some(59)
        );
        assert_eq!(
            named("lift-2distractors", Mixing::Mopoe, Recon::Mse),
            Some(1)
        );
        assert_eq!(
            named("reach-lift-insert-close-var1", Mixing::Mvae, Recon::Sigma),
            Some(16)
        );
        assert_eq!(named("reach-var3", Mixing::Mmvae, Recon::Sigma), Some(64));
        // Table II has no MSE column and no MoPoE row.
        assert_eq!(named("reach-var3", Mixing::Mvae, Recon::Mse), None);
        assert_eq!(named("reach-var3", Mixing::Mopoe, Recon::Sigma), None);
        // A task set the paper does not tabulate has no number.
        let odd = [Task::MoveLeft, Task::MoveRight];
        let fixed = Layout::Tabletop(Complexity::Fixed);
        assert_eq!(tabulated(&odd, fixed, Mixing::Mvae, Recon::Sigma), None);
    }

    #[test]
    fn every_table_cell_is_a_real_preset() {
        for (tasks, _) in TABLE1_COLUMNS {
            for (row, _) in TABLE1_ROWS {
                assert!(
                    preset(tasks, Layout::Tabletop(row)).is_some(),
                    "{tasks:?} {row:?}"
                );
            }
        }
        for (task, _) in TABLE2_ROWS {
            for (v, _) in TABLE2_COLUMNS {
                assert!(
                    preset(&[task], Layout::Drawer(v)).is_some(),
                    "{task:?} {v:?}"
                );
            }
        }
    }

    /// A table row: its first two labels (empty where the row has fewer) and its "a / b" pairs.
    type PairRow = (String, String, Vec<(u8, u8)>);

    /// The rows of the `| ... |` tables of a Markdown section that hold "a / b" pairs.
    fn pair_rows(section: &str) -> Vec<PairRow> {
        section
            .lines()
            .filter(|l| l.starts_with('|') && l.contains(" / "))
            .map(|l| {
                let cells: Vec<&str> = l.trim_matches('|').split('|').map(str::trim).collect();
                let first = cells.iter().position(|c| c.contains(" / ")).unwrap();
                let pairs = cells[first..]
                    .iter()
                    .map(|c| {
                        let (a, b) = c.split_once(" / ").unwrap();
                        (a.parse().unwrap(), b.parse().unwrap())
                    })
                    .collect();
                let label = |i: usize| cells.get(i).filter(|_| i < first).map_or("", |c| c);
                (label(0).to_string(), label(1).to_string(), pairs)
            })
            .collect()
    }

    #[test]
    fn the_spec_page_holds_the_numbers_of_the_code() {
        let page = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/spec.md"))
            .unwrap();
        let section = &page[page.find("## §7").unwrap()..page.find("## §8").unwrap()];
        let (table_one, table_two) = section.split_at(section.find("Table II").unwrap());
        let mut scene = String::new();
        let mut rows = 0;
        for (label, model, pairs) in pair_rows(table_one) {
            if !label.is_empty() {
                scene = label;
            }
            let key = match scene.as_str() {
                "1 fixed" => Complexity::Fixed,
                "1 random" => Complexity::Random,
                "+ 1 distractor" => Complexity::Distractors(1),
                "+ 2 distractors" => Complexity::Distractors(2),
                other => panic!("scene row {other:?}"),
            };
            let m = match model.as_str() {
                "MVAE" => Mixing::Mvae,
                "MMVAE" => Mixing::Mmvae,
                "MoPoE" => Mixing::Mopoe,
                other => panic!("model {other:?}"),
            };
            let (mse, sigma) = table1(key, m).unwrap();
            let code: Vec<(u8, u8)> = mse.into_iter().zip(sigma).collect();
            assert_eq!(pairs, code, "{scene} {model}");
            rows += 1;
        }
        assert_eq!(rows, 12);
        let two = pair_rows(table_two);
        assert_eq!(two.len(), 4);
        for (i, (_, _, pairs)) in two.iter().enumerate() {
            let (mvae, mmvae) = (
                table2(i, Mixing::Mvae).unwrap(),
                table2(i, Mixing::Mmvae).unwrap(),
            );
            let code: Vec<(u8, u8)> = mvae.into_iter().zip(mmvae).collect();
            assert_eq!(pairs, &code, "Table II row {i}");
        }
    }
}
