//! The paper's published numbers, to print beside ours: Table 1 (with ACC from Sec. 5.1 and
//! CartPole from Sec. 2) and the model-accuracy percentages of Sec. 5.2.

/// A row of the paper's Table 1: benchmark, marvel name, paper dims, baseline AbsLoss, K, Iters.
pub struct PaperRow {
    pub paper_name: &'static str,
    pub bench: &'static str,
    pub dims: usize,
    pub abs_loss: Option<f64>,
    pub k: Option<usize>,
    pub iters: usize,
}

/// The paper's published numbers (Table 1; ACC from Sec. 5.1, Fig. 4; CartPole from Sec. 2,
/// where the loss reaches zero at iteration 65).
pub const PAPER: &[PaperRow] = &[
    PaperRow {
        paper_name: "MagneticSup",
        bench: "magnetic-sup",
        dims: 2,
        abs_loss: Some(33.78),
        k: Some(1),
        iters: 352,
    },
    PaperRow {
        paper_name: "Pendulum",
        bench: "lin-pendulum",
        dims: 2,
        abs_loss: Some(2.03),
        k: Some(3),
        iters: 400,
    },
    PaperRow {
        paper_name: "Satellite",
        bench: "satellite",
        dims: 2,
        abs_loss: Some(6.17),
        k: Some(3),
        iters: 224,
    },
    PaperRow {
        paper_name: "Helicopter",
        bench: "helicopter",
        dims: 3,
        abs_loss: Some(0.43),
        k: Some(3),
        iters: 574,
    },
    PaperRow {
        paper_name: "MagneticPtr",
        bench: "magnetic-ptr",
        dims: 3,
        abs_loss: Some(0.47),
        k: Some(9),
        iters: 859,
    },
    PaperRow {
        paper_name: "InverPendulum",
        bench: "inver-pendulum",
        dims: 4,
        abs_loss: Some(0.31),
        k: Some(3),
        iters: 1738,
    },
    PaperRow {
        paper_name: "4CarPlatoon",
        bench: "car-platoon-4",
        dims: 8,
        abs_loss: Some(1.33),
        k: Some(10),
        iters: 121,
    },
    PaperRow {
        paper_name: "ACC",
        bench: "acc",
        dims: 6,
        abs_loss: None,
        k: None,
        iters: 63,
    },
    PaperRow {
        paper_name: "CartPole",
        bench: "cartpole",
        dims: 4,
        abs_loss: None,
        k: None,
        iters: 65,
    },
];

/// The Table 1 row of a benchmark (by marvel's name), if the paper reports one.
pub fn table1_row(bench: &str) -> Option<&'static PaperRow> {
    PAPER.iter().find(|r| r.bench == bench)
}

/// The paper's share of real states outside the learned model's boxes (Sec. 5.2), in percent.
pub const PAPER_INACCURACY: &[(&str, f64)] = &[
    ("hopper", 0.37),
    ("reacher", 0.0),
    ("pusher", 1.17),
    ("thrower", 0.007),
];

/// The paper's inaccuracy percentage of a MuJoCo task, if it reports one.
pub fn inaccuracy_percent(task: &str) -> Option<f64> {
    PAPER_INACCURACY
        .iter()
        .find(|(t, _)| *t == task)
        .map(|(_, p)| *p)
}
