//! A job's progress as the API shows it: states solved of the candidates, overall and per stage.

use serde::{Deserialize, Serialize};

use crate::planner::Progress;

/// One stage's progress.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct StageProgressView {
    pub stage: usize,
    /// FEM-solved states of the stage so far.
    pub solved: usize,
    /// Candidate states of the stage so far (an upper bound on the solves: the lazy search stops
    /// long before; it grows when the stage is widened to the next chord ratio).
    pub candidates: usize,
}

/// Progress of a planning run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ProgressView {
    /// `preparing` (meshing, draping), `planning`, `done`.
    pub phase: String,
    pub stages: usize,
    pub states_done: usize,
    pub states_total: usize,
    pub per_stage: Vec<StageProgressView>,
}

impl ProgressView {
    pub fn preparing() -> Self {
        Self {
            phase: "preparing".into(),
            ..Self::default()
        }
    }

    /// Folds one planner progress report in.
    pub fn update(&mut self, p: &Progress) {
        self.phase = "planning".into();
        self.stages = p.stages;
        self.states_done = p.done;
        self.states_total = p.total;
        if self.per_stage.len() != p.candidates.len() {
            self.per_stage = p
                .candidates
                .iter()
                .enumerate()
                .map(|(stage, &candidates)| StageProgressView {
                    stage,
                    solved: 0,
                    candidates,
                })
                .collect();
        }
        // A stage widened to the next chord ratio has more candidates than it started with.
        for (s, &c) in self.per_stage.iter_mut().zip(&p.candidates) {
            s.candidates = c;
        }
        // The first report (done = 0) only announces the candidates.
        if p.done > 0
            && let Some(s) = self.per_stage.get_mut(p.stage)
        {
            s.solved += 1;
        }
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("progress serialises")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_solves_per_stage() {
        let mut v = ProgressView::preparing();
        let mut p = Progress {
            stage: 0,
            stages: 2,
            done: 0,
            total: 5,
            candidates: vec![3, 2],
            last_solve_s: 0.0,
        };
        v.update(&p);
        assert_eq!(v.per_stage[0].solved, 0);
        for (d, s) in [(1, 1), (2, 0), (3, 1)] {
            p.done = d;
            p.stage = s;
            v.update(&p);
        }
        assert_eq!(
            v.per_stage.iter().map(|s| s.solved).collect::<Vec<_>>(),
            [1, 2]
        );
        assert_eq!((v.states_done, v.states_total), (3, 5));
        // Stage 1 widened: its candidates grow, its solves are kept.
        p.candidates = vec![3, 4];
        p.total = 7;
        p.done = 4;
        v.update(&p);
        assert_eq!(
            v.per_stage
                .iter()
                .map(|s| (s.solved, s.candidates))
                .collect::<Vec<_>>(),
            [(1, 3), (3, 4)]
        );
    }
}
