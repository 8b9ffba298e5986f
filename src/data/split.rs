//! The train / held-out split of a dataset's episodes, shared by the trainers.

/// The episodes of a dataset split into training and held-out ones.
pub fn split(n: usize, holdout_every: usize) -> (Vec<usize>, Vec<usize>) {
    if holdout_every < 2 || n < 2 {
        return ((0..n).collect(), vec![]);
    }
    (0..n).partition(|i| (i % holdout_every) != holdout_every - 1)
}
