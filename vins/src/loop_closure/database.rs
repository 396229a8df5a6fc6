//! The image database of place recognition (DBoW2's `TemplatedDatabase` and DLoopDetector's
//! loop test, as VINS-Mono's `pose_graph` uses them).
//!
//! * Inverse index: word → `(image, weight)` of every image containing it; a query touches
//!   only the images sharing a word with it.
//! * Direct index: image → nodes at level `l` → features (kept for verification).
//! * Score: DBoW2's L1 score `s(v, w) = Σ_i min(v_i, w_i)` ([`BowVector::l1_score`]).
//! * Loop test ([`Database::detect`]) for the query `v_t`, against images older than
//!   `t − exclude_recent`: `η(v_t, v_j) = s(v_t, v_j) / s(v_t, v_{t−1})` (normalised by the
//!   score against the previous image: how similar an image of the *same* place looks),
//!   candidates with `η ≥ α`; candidates with consecutive ids (gaps ≤ `island_gap`) are
//!   grouped into islands scored by the sum of their `η`; the best island must overlap or
//!   follow the best island of the previous queries (gap ≤ `max_temporal_gap`) for
//!   `temporal_matches` consecutive queries; the answer is the best image of that island.

use std::collections::HashMap;

use serde::{Deserialize, Serialize};

use super::vocabulary::{BowVector, FeatureVector};

/// Options of [`Database::detect`] (DLoopDetector's defaults unless said).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DatabaseOptions {
    /// Largest number of images returned by a query.
    pub max_results: usize,
    /// Minimum normalised score `α`.
    pub min_normalized_score: f64,
    /// Queries whose score against the previous image is below this are skipped (the
    /// normalisation would be meaningless).
    pub min_prior_score: f64,
    /// The last `exclude_recent` images are not loop candidates (VINS-Mono: 50 frames).
    pub exclude_recent: usize,
    /// Largest gap between the ids of consecutive members of an island.
    pub island_gap: usize,
    /// Number of consecutive queries whose best islands must agree.
    pub temporal_matches: usize,
    /// Largest gap between the islands of consecutive queries.
    pub max_temporal_gap: usize,
}

impl Default for DatabaseOptions {
    fn default() -> Self {
        Self {
            max_results: 50,
            min_normalized_score: 0.3,
            min_prior_score: 0.005,
            exclude_recent: 20,
            island_gap: 3,
            temporal_matches: 2,
            max_temporal_gap: 3,
        }
    }
}

/// One image of a query's answer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QueryResult {
    /// Image id (order of [`Database::add`]).
    pub image: usize,
    /// L1 score.
    pub score: f64,
}

/// A loop candidate that passed the normalised score, island and temporal tests.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopCandidate {
    /// Best image of the island.
    pub image: usize,
    /// Its L1 score.
    pub score: f64,
    /// Its normalised score `η`.
    pub normalized_score: f64,
    /// The island `[first, last]` image ids.
    pub island: (usize, usize),
    /// Number of consecutive queries with agreeing islands.
    pub consistent_queries: usize,
}

#[derive(Debug, Clone, PartialEq)]
struct Entry {
    bow: BowVector,
    features: FeatureVector,
}

/// Inverse + direct index with the loop test (see the module docs).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Database {
    options: DatabaseOptions,
    entries: Vec<Entry>,
    inverse: HashMap<u32, Vec<(u32, f64)>>,
    /// Best island of the last query and the number of agreeing queries.
    last_island: Option<(usize, usize)>,
    consistent: usize,
    /// Images `0..session_start` come from a loaded map ([`Self::start_session`]).
    session_start: usize,
}

impl Database {
    /// An empty database.
    pub fn new(options: DatabaseOptions) -> Self {
        Self {
            options,
            ..Default::default()
        }
    }

    /// The options.
    pub fn options(&self) -> &DatabaseOptions {
        &self.options
    }

    /// Number of images.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether the database holds no image.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Adds an image; returns its id (`0, 1, …`).
    pub fn add(&mut self, bow: BowVector, features: FeatureVector) -> usize {
        let id = self.entries.len();
        for &(w, v) in &bow.0 {
            self.inverse.entry(w).or_default().push((id as u32, v));
        }
        self.entries.push(Entry { bow, features });
        id
    }

    /// The bag-of-words vector of an image.
    pub fn bow(&self, image: usize) -> Option<&BowVector> {
        self.entries.get(image).map(|e| &e.bow)
    }

    /// The direct index of an image.
    pub fn features(&self, image: usize) -> Option<&FeatureVector> {
        self.entries.get(image).map(|e| &e.features)
    }

    /// The `max_results` best images with id `< below` by L1 score, best first (ties: the
    /// older image first). Only images sharing a word with `bow` are scored (inverse index).
    pub fn query(&self, bow: &BowVector, max_results: usize, below: usize) -> Vec<QueryResult> {
        let mut acc: HashMap<u32, f64> = HashMap::new();
        for &(w, q) in &bow.0 {
            if let Some(list) = self.inverse.get(&w) {
                for &(img, v) in list {
                    if (img as usize) < below {
                        *acc.entry(img).or_insert(0.0) += q.min(v);
                    }
                }
            }
        }
        let mut out: Vec<QueryResult> = acc
            .into_iter()
            .map(|(image, score)| QueryResult {
                image: image as usize,
                score,
            })
            .collect();
        out.sort_by(|a, b| b.score.total_cmp(&a.score).then(a.image.cmp(&b.image)));
        out.truncate(max_results);
        out
    }

    /// Starts a new session after the images added so far (a loaded map): they stay loop
    /// candidates whatever `exclude_recent` says, and the first image of the session is not
    /// normalised by the map's last image (another place).
    pub fn start_session(&mut self) {
        self.session_start = self.entries.len();
        self.reset_temporal();
    }

    /// First image id of the current session (0 without a loaded map).
    pub fn session_start(&self) -> usize {
        self.session_start
    }

    /// Forgets the temporal-consistency state (e.g. after a tracking reset).
    pub fn reset_temporal(&mut self) {
        self.last_island = None;
        self.consistent = 0;
    }

    /// The loop test for `bow` as the next image (id [`Self::len`], not added; see the
    /// module docs). Updates the temporal-consistency state. Images of a loaded map
    /// ([`Self::start_session`]) are candidates from the session's first image on.
    pub fn detect(&mut self, bow: &BowVector) -> Option<LoopCandidate> {
        let o = self.options;
        let n = self.entries.len();
        let below = n.saturating_sub(o.exclude_recent).max(self.session_start);
        if below == 0 || bow.is_empty() {
            self.reset_temporal();
            return None;
        }
        // The previous image of this session (none for the session's first image).
        let prior = self
            .entries
            .last()
            .filter(|_| n > self.session_start)
            .map_or(0.0, |prev| bow.l1_score(&prev.bow));
        if !(prior >= o.min_prior_score) {
            return None;
        }
        let mut kept: Vec<(usize, f64, f64)> = self
            .query(bow, o.max_results, below)
            .into_iter()
            .map(|r| (r.image, r.score, r.score / prior))
            .filter(|r| r.2 >= o.min_normalized_score)
            .collect();
        if kept.is_empty() {
            self.reset_temporal();
            return None;
        }
        kept.sort_by_key(|r| r.0);
        // Islands: (first, last, Σ η, best member (image, score, η)).
        type Island = (usize, usize, f64, (usize, f64, f64));
        let mut islands: Vec<Island> = Vec::new();
        for r in kept {
            match islands.last_mut() {
                Some(is) if r.0 - is.1 <= o.island_gap => {
                    is.1 = r.0;
                    is.2 += r.2;
                    if r.1 > is.3 .1 {
                        is.3 = r;
                    }
                }
                _ => islands.push((r.0, r.0, r.2, r)),
            }
        }
        let best = islands.iter().copied().max_by(|a, b| a.2.total_cmp(&b.2))?;
        let agrees = self.last_island.is_some_and(|(a, b)| {
            // Gap between [a, b] and [best.0, best.1] (0 when they overlap).
            let gap = if best.0 > b {
                best.0 - b
            } else {
                a.saturating_sub(best.1)
            };
            gap <= o.max_temporal_gap
        });
        self.consistent = if agrees { self.consistent + 1 } else { 1 };
        self.last_island = Some((best.0, best.1));
        (self.consistent >= o.temporal_matches).then_some(LoopCandidate {
            image: best.3 .0,
            score: best.3 .1,
            normalized_score: best.3 .2,
            island: (best.0, best.1),
            consistent_queries: self.consistent,
        })
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn bow(words: &[u32]) -> BowVector {
        let v = 1.0 / words.len() as f64;
        BowVector(words.iter().map(|&w| (w, v)).collect())
    }

    #[test]
    fn inverse_index_scores_equal_direct_l1() {
        let mut db = Database::new(DatabaseOptions::default());
        let imgs = [
            bow(&[1, 2, 3, 4]),
            bow(&[3, 4, 5, 6]),
            bow(&[7, 8]),
            bow(&[1, 2, 3, 9]),
        ];
        for b in &imgs {
            db.add(b.clone(), FeatureVector::default());
        }
        let q = bow(&[1, 2, 3, 10]);
        let r = db.query(&q, 10, 4);
        assert_eq!(r[0].image, 0);
        assert_eq!(r.len(), 3); // image 2 shares no word
        for x in &r {
            assert!((x.score - q.l1_score(&imgs[x.image])).abs() < 1e-12);
        }
        assert!(db.query(&q, 10, 1).iter().all(|x| x.image < 1));
        assert_eq!(db.query(&q, 1, 4).len(), 1);
    }

    /// A "trajectory" of 60 places, each image sharing words with its neighbours; the
    /// second half revisits places 5..25.
    #[test]
    fn detects_the_revisit_with_islands_and_consistency() {
        let place = |p: u32| {
            bow(&[
                10 * p,
                10 * p + 1,
                10 * p + 2,
                10 * (p + 1),
                10 * (p + 1) + 1,
            ])
        };
        let mut db = Database::new(DatabaseOptions::default());
        let mut found = Vec::new();
        let sequence: Vec<u32> = (0..40).chain(5..25).collect();
        for (t, &p) in sequence.iter().enumerate() {
            let b = place(p);
            if let Some(c) = db.detect(&b) {
                found.push((t, c.image));
            }
            db.add(b, FeatureVector::default());
        }
        // No loop during the first pass; the first revisit has no prior score (its previous image
        // is another place), the second is the first of two agreeing queries, then every one.
        assert!(found.iter().all(|&(t, _)| t >= 40));
        assert_eq!(found.len(), 18, "{found:?}");
        for (t, img) in found {
            assert_eq!(sequence[img], sequence[t]);
        }
    }

    /// A loaded map of 40 places, then a session revisiting places 30..40 from its start:
    /// candidates from the second query on (the first has no prior), not after 20 images.
    #[test]
    fn a_loaded_map_is_a_candidate_from_the_start_of_the_session() {
        let place = |p: u32| bow(&[10 * p, 10 * p + 1, 10 * (p + 1), 10 * (p + 1) + 1]);
        let mut db = Database::new(DatabaseOptions::default());
        for p in 0..40 {
            db.add(place(p), FeatureVector::default());
        }
        db.start_session();
        assert_eq!(db.session_start(), 40);
        let mut found = Vec::new();
        for (t, p) in (30..40).enumerate() {
            let b = place(p);
            if let Some(c) = db.detect(&b) {
                found.push((t, c.image));
            }
            db.add(b, FeatureVector::default());
        }
        assert_eq!(found.first().map(|f| f.0), Some(2), "{found:?}");
        assert!(found.iter().all(|&(t, img)| img == 30 + t), "{found:?}");
    }
}
