//! A vocabulary tree of binary descriptors (Nistér & Stewénius; DBoW2 as VINS-Mono uses it).
//!
//! Training clusters the descriptors of a set of images hierarchically: at every node the
//! descriptors are split into `k` clusters by k-medians (k-means++ seeding with `D²`
//! weighting on the Hamming distance `D`, centres the bitwise majority of their members),
//! down to depth `L`; a node with at most `k` descriptors makes each its own leaf. The leaves
//! are the words (at most `kᴸ`). Word `i` has the TF-IDF weight `idf_i = ln(N / n_i)`, `N`
//! the number of training images and `n_i` those containing the word (0 if none).
//!
//! An image's descriptors are turned into a bag-of-words vector `v` by descending the tree
//! (nearest child by Hamming distance at every level): `v_i = Σ_{features in word i} idf_i`,
//! then `‖v‖₁ = 1` (the term frequency is the count; the `1/n_d` factor cancels in the
//! normalisation). The direct index keeps, for every node at level `l` (root = level 0), the
//! features that went through it.
//!
//! Files: a 8-byte header (`b"VBOW"`, format version as little-endian `u32`) followed by the
//! [postcard](https://docs.rs/postcard) encoding of the tree (compact varints, serde).

use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::brief::{Descriptor, BRIEF_BITS};
use super::LoopClosureError;

const MAGIC: &[u8; 4] = b"VBOW";
const FORMAT_VERSION: u32 = 1;
const NO_WORD: u32 = u32::MAX;

/// Options of [`Vocabulary::train`] (DBoW2 / VINS-Mono: `k = 10`, `L = 6`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct VocabularyOptions {
    /// Branching factor `k` (≥ 2).
    pub branching: usize,
    /// Depth `L` (≥ 1).
    pub depth: usize,
    /// Largest number of k-medians iterations per node.
    pub max_iterations: usize,
    /// Seed of the k-means++ draws.
    pub seed: u64,
}

impl Default for VocabularyOptions {
    fn default() -> Self {
        Self {
            branching: 10,
            depth: 6,
            max_iterations: 25,
            seed: 0,
        }
    }
}

/// A bag-of-words vector: `(word, weight)` sorted by word, `Σ weight = 1` (or empty).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct BowVector(pub Vec<(u32, f64)>);

impl BowVector {
    /// DBoW2's L1 score `s(v, w) = 1 − ½‖v − w‖₁ = Σ_i min(v_i, w_i)` (both normalised,
    /// non-negative), in `[0, 1]`.
    pub fn l1_score(&self, other: &BowVector) -> f64 {
        let (a, b) = (&self.0, &other.0);
        let (mut i, mut j, mut s) = (0, 0, 0.0);
        while i < a.len() && j < b.len() {
            match a[i].0.cmp(&b[j].0) {
                std::cmp::Ordering::Less => i += 1,
                std::cmp::Ordering::Greater => j += 1,
                std::cmp::Ordering::Equal => {
                    s += a[i].1.min(b[j].1);
                    i += 1;
                    j += 1;
                }
            }
        }
        s
    }

    /// Number of distinct words.
    pub fn len(&self) -> usize {
        self.0.len()
    }

    /// Whether no word has weight.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

/// The direct index of one image: `(node at level l, indices of its features)` sorted by node.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct FeatureVector(pub Vec<(u32, Vec<u32>)>);

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Node {
    descriptor: Descriptor,
    children: Vec<u32>,
    /// Word id of a leaf, [`NO_WORD`] otherwise.
    word: u32,
    level: u8,
}

/// A trained vocabulary tree (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Vocabulary {
    branching: usize,
    depth: usize,
    /// Node 0 is the root.
    nodes: Vec<Node>,
    /// `idf` weight of every word.
    weights: Vec<f64>,
}

impl Vocabulary {
    /// Trains a vocabulary on the descriptors of `images` (one list per image; see the module
    /// docs).
    pub fn train(
        images: &[Vec<Descriptor>],
        options: &VocabularyOptions,
    ) -> Result<Self, LoopClosureError> {
        if options.branching < 2 || options.depth < 1 || options.depth > 16 {
            return Err(LoopClosureError::Training(format!(
                "branching {} and depth {} (depth at most 16)",
                options.branching, options.depth
            )));
        }
        let all: Vec<Descriptor> = images.iter().flatten().copied().collect();
        if all.is_empty() {
            return Err(LoopClosureError::Training("no descriptors".into()));
        }
        let mut nodes = vec![Node {
            descriptor: Descriptor::default(),
            children: Vec::new(),
            word: NO_WORD,
            level: 0,
        }];
        // Depth-first with an explicit stack: (node, member indices).
        let mut stack: Vec<(u32, Vec<u32>)> = vec![(0, (0..all.len() as u32).collect())];
        while let Some((node, members)) = stack.pop() {
            let level = nodes[node as usize].level as usize;
            if level >= options.depth {
                continue;
            }
            let clusters: Vec<(Descriptor, Vec<u32>)> = if members.len() <= options.branching {
                members
                    .iter()
                    .map(|&m| (all[m as usize], vec![m]))
                    .collect()
            } else {
                let mut rng = ChaCha8Rng::seed_from_u64(
                    options.seed ^ (node as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
                );
                k_medians(
                    &all,
                    &members,
                    options.branching,
                    options.max_iterations,
                    &mut rng,
                )
            };
            // A split that keeps everything in one cluster of identical descriptors is final.
            let single = clusters.len() == 1;
            for (centre, cluster) in clusters {
                let id = nodes.len() as u32;
                nodes.push(Node {
                    descriptor: centre,
                    children: Vec::new(),
                    word: NO_WORD,
                    level: (level + 1) as u8,
                });
                nodes[node as usize].children.push(id);
                let identical = cluster.iter().all(|&m| all[m as usize] == centre);
                if cluster.len() > 1 && !(single && identical) {
                    stack.push((id, cluster));
                }
            }
        }
        // Words: the leaves, numbered in node order.
        let mut num_words = 0u32;
        for n in nodes.iter_mut() {
            if n.children.is_empty() && n.level > 0 {
                n.word = num_words;
                num_words += 1;
            }
        }
        let mut voc = Self {
            branching: options.branching,
            depth: options.depth,
            nodes,
            weights: vec![0.0; num_words as usize],
        };
        // idf_i = ln(N / n_i).
        let mut images_with = vec![0usize; num_words as usize];
        let mut seen = vec![usize::MAX; num_words as usize];
        for (k, img) in images.iter().enumerate() {
            for d in img {
                let (w, _) = voc.descend(d, 0);
                if seen[w as usize] != k {
                    seen[w as usize] = k;
                    images_with[w as usize] += 1;
                }
            }
        }
        let n = images.len() as f64;
        for (w, &c) in images_with.iter().enumerate() {
            voc.weights[w] = if c > 0 { (n / c as f64).ln() } else { 0.0 };
        }
        Ok(voc)
    }

    /// Branching factor `k`.
    pub fn branching(&self) -> usize {
        self.branching
    }

    /// Depth `L`.
    pub fn depth(&self) -> usize {
        self.depth
    }

    /// Number of words (leaves).
    pub fn num_words(&self) -> usize {
        self.weights.len()
    }

    /// The `idf` weight of a word.
    pub fn word_weight(&self, word: u32) -> Option<f64> {
        self.weights.get(word as usize).copied()
    }

    /// `(word, node at level min(level, leaf level))` of a descriptor.
    fn descend(&self, d: &Descriptor, level: usize) -> (u32, u32) {
        let mut node = 0usize;
        let mut at_level = 0u32;
        loop {
            let n = &self.nodes[node];
            if n.level as usize <= level {
                at_level = node as u32;
            }
            if n.children.is_empty() {
                return (n.word, at_level);
            }
            let mut best = (u32::MAX, n.children[0]);
            for &c in &n.children {
                let dist = self.nodes[c as usize].descriptor.distance(d);
                if dist < best.0 {
                    best = (dist, c);
                }
            }
            node = best.1 as usize;
        }
    }

    /// The word of a descriptor.
    pub fn word(&self, d: &Descriptor) -> u32 {
        self.descend(d, 0).0
    }

    /// The bag-of-words vector of an image's descriptors (see the module docs).
    pub fn transform(&self, descriptors: &[Descriptor]) -> BowVector {
        self.transform_with_direct_index(descriptors, 0).0
    }

    /// The bag-of-words vector and the direct index at level `level` (root = 0; nodes deeper
    /// than a leaf are the leaf).
    pub fn transform_with_direct_index(
        &self,
        descriptors: &[Descriptor],
        level: usize,
    ) -> (BowVector, FeatureVector) {
        let mut words: Vec<(u32, f64)> = Vec::with_capacity(descriptors.len());
        let mut nodes: Vec<(u32, u32)> = Vec::with_capacity(descriptors.len());
        for (i, d) in descriptors.iter().enumerate() {
            let (w, n) = self.descend(d, level);
            if w == NO_WORD {
                continue;
            }
            words.push((w, self.weights[w as usize]));
            nodes.push((n, i as u32));
        }
        words.sort_by_key(|x| x.0);
        let mut bow: Vec<(u32, f64)> = Vec::new();
        for (w, v) in words {
            match bow.last_mut() {
                Some(last) if last.0 == w => last.1 += v,
                _ => bow.push((w, v)),
            }
        }
        bow.retain(|x| x.1 > 0.0);
        let sum: f64 = bow.iter().map(|x| x.1).sum();
        if sum > 0.0 {
            bow.iter_mut().for_each(|x| x.1 /= sum);
        }
        nodes.sort_unstable();
        let mut fv: Vec<(u32, Vec<u32>)> = Vec::new();
        for (n, i) in nodes {
            match fv.last_mut() {
                Some(last) if last.0 == n => last.1.push(i),
                _ => fv.push((n, vec![i])),
            }
        }
        (BowVector(bow), FeatureVector(fv))
    }

    /// The file bytes (see the module docs).
    pub fn to_bytes(&self) -> Result<Vec<u8>, LoopClosureError> {
        let mut out = MAGIC.to_vec();
        out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        let body =
            postcard::to_allocvec(self).map_err(|e| LoopClosureError::Format(e.to_string()))?;
        out.extend_from_slice(&body);
        Ok(out)
    }

    /// A vocabulary from file bytes; checks the header and the tree's consistency.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, LoopClosureError> {
        if bytes.len() < 8 || &bytes[..4] != MAGIC {
            return Err(LoopClosureError::Format(
                "not a vocabulary (bad header)".into(),
            ));
        }
        let version = u32::from_le_bytes([bytes[4], bytes[5], bytes[6], bytes[7]]);
        if version != FORMAT_VERSION {
            return Err(LoopClosureError::Format(format!(
                "format version {version}, this build reads {FORMAT_VERSION}"
            )));
        }
        let voc: Self = postcard::from_bytes(&bytes[8..])
            .map_err(|e| LoopClosureError::Format(e.to_string()))?;
        voc.validate()?;
        Ok(voc)
    }

    fn validate(&self) -> Result<(), LoopClosureError> {
        let bad = |m: &str| Err(LoopClosureError::Format(m.to_string()));
        if self.nodes.is_empty() {
            return bad("no root node");
        }
        let n = self.nodes.len() as u32;
        for (i, node) in self.nodes.iter().enumerate() {
            if node.children.iter().any(|&c| c >= n || c as usize <= i) {
                return bad("a child index is out of range");
            }
            if node.children.is_empty() && i > 0 && node.word as usize >= self.weights.len() {
                return bad("a leaf has no valid word");
            }
        }
        if self.weights.iter().any(|w| !w.is_finite()) {
            return bad("a word weight is not finite");
        }
        Ok(())
    }

    /// Writes the vocabulary file.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), LoopClosureError> {
        let path = path.as_ref();
        std::fs::write(path, self.to_bytes()?).map_err(|e| LoopClosureError::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        })
    }

    /// Reads a vocabulary file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, LoopClosureError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|e| LoopClosureError::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        Self::from_bytes(&bytes)
    }
}

/// Bitwise majority of the members (bit set when more than half of them have it).
fn majority(all: &[Descriptor], members: &[u32]) -> Descriptor {
    let mut counts = [0u32; BRIEF_BITS];
    for &m in members {
        let d = &all[m as usize];
        for (w, word) in d.0.iter().enumerate() {
            let mut bits = *word;
            while bits != 0 {
                let b = bits.trailing_zeros() as usize;
                counts[w * 64 + b] += 1;
                bits &= bits - 1;
            }
        }
    }
    let mut out = Descriptor::default();
    let n = members.len() as u32;
    for (i, &c) in counts.iter().enumerate() {
        if 2 * c > n {
            out.set_bit(i);
        }
    }
    out
}

/// k-medians of `members` with k-means++ seeding; returns the non-empty clusters.
fn k_medians(
    all: &[Descriptor],
    members: &[u32],
    k: usize,
    max_iterations: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<(Descriptor, Vec<u32>)> {
    // k-means++: first centre uniform, then ∝ D².
    let mut centres: Vec<Descriptor> =
        vec![all[members[rng.random_range(0..members.len())] as usize]];
    let mut d2: Vec<f64> = members
        .iter()
        .map(|&m| (all[m as usize].distance(&centres[0]) as f64).powi(2))
        .collect();
    while centres.len() < k {
        let total: f64 = d2.iter().sum();
        if !(total > 0.0) {
            break;
        }
        let mut target = rng.random_range(0.0..total);
        let mut pick = members.len() - 1;
        for (i, &v) in d2.iter().enumerate() {
            if target < v {
                pick = i;
                break;
            }
            target -= v;
        }
        let c = all[members[pick] as usize];
        centres.push(c);
        for (v, &m) in d2.iter_mut().zip(members) {
            *v = v.min((all[m as usize].distance(&c) as f64).powi(2));
        }
    }
    let mut assign = vec![usize::MAX; members.len()];
    for _ in 0..max_iterations.max(1) {
        let mut changed = false;
        for (a, &m) in assign.iter_mut().zip(members) {
            let d = &all[m as usize];
            let mut best = (u32::MAX, 0);
            for (c, centre) in centres.iter().enumerate() {
                let dist = centre.distance(d);
                if dist < best.0 {
                    best = (dist, c);
                }
            }
            if *a != best.1 {
                *a = best.1;
                changed = true;
            }
        }
        if !changed {
            break;
        }
        for (c, centre) in centres.iter_mut().enumerate() {
            let cluster: Vec<u32> = members
                .iter()
                .zip(&assign)
                .filter(|(_, &a)| a == c)
                .map(|(&m, _)| m)
                .collect();
            if !cluster.is_empty() {
                *centre = majority(all, &cluster);
            }
        }
    }
    let mut clusters: Vec<(Descriptor, Vec<u32>)> =
        centres.iter().map(|&c| (c, Vec::new())).collect();
    for (&a, &m) in assign.iter().zip(members) {
        clusters[a].1.push(m);
    }
    clusters.retain(|c| !c.1.is_empty());
    clusters
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn random_descriptor(rng: &mut ChaCha8Rng) -> Descriptor {
        Descriptor([rng.random(), rng.random(), rng.random(), rng.random()])
    }

    /// Flips `n` random bits.
    fn perturb(d: &Descriptor, n: usize, rng: &mut ChaCha8Rng) -> Descriptor {
        let mut out = *d;
        for _ in 0..n {
            let b = rng.random_range(0..BRIEF_BITS);
            out.0[b / 64] ^= 1 << (b % 64);
        }
        out
    }

    /// 40 "places", each a set of 30 prototype descriptors; images are noisy copies.
    fn places(rng: &mut ChaCha8Rng) -> Vec<Vec<Descriptor>> {
        (0..40)
            .map(|_| (0..30).map(|_| random_descriptor(rng)).collect())
            .collect()
    }

    #[test]
    fn tree_shape_weights_and_round_trip() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let protos = places(&mut rng);
        let images: Vec<Vec<Descriptor>> = protos
            .iter()
            .map(|p| p.iter().map(|d| perturb(d, 10, &mut rng)).collect())
            .collect();
        let opts = VocabularyOptions {
            branching: 4,
            depth: 4,
            ..Default::default()
        };
        let voc = Vocabulary::train(&images, &opts).unwrap();
        assert!(
            voc.num_words() > 100 && voc.num_words() <= 256,
            "{}",
            voc.num_words()
        );
        assert!(voc
            .nodes
            .iter()
            .all(|n| n.children.len() <= 4 && n.level as usize <= 4));
        // A word in one training image only has idf ln(40).
        let max = voc.weights.iter().cloned().fold(0.0, f64::max);
        assert!((max - 40f64.ln()).abs() < 1e-12);
        // Same image → score 1; a noisy copy of the same place scores far above another place.
        let v0 = voc.transform(&images[0]);
        assert!((v0.0.iter().map(|x| x.1).sum::<f64>() - 1.0).abs() < 1e-12);
        assert!((v0.l1_score(&v0) - 1.0).abs() < 1e-12);
        let again: Vec<Descriptor> = protos[0].iter().map(|d| perturb(d, 10, &mut rng)).collect();
        let s_same = v0.l1_score(&voc.transform(&again));
        let s_other = v0.l1_score(&voc.transform(&images[1]));
        assert!(s_same > 3.0 * s_other, "{s_same} {s_other}");
        // Direct index: every feature appears once, under level-2 nodes.
        let (_, fv) = voc.transform_with_direct_index(&images[0], 2);
        let mut all: Vec<u32> = fv.0.iter().flat_map(|x| x.1.iter().copied()).collect();
        all.sort_unstable();
        assert_eq!(all, (0..30).collect::<Vec<_>>());
        assert!(fv.0.iter().all(|(n, _)| voc.nodes[*n as usize].level <= 2));
        // Serde round trip and a corrupt file.
        let bytes = voc.to_bytes().unwrap();
        assert_eq!(Vocabulary::from_bytes(&bytes).unwrap(), voc);
        assert!(Vocabulary::from_bytes(&bytes[..bytes.len() / 2]).is_err());
        assert!(Vocabulary::from_bytes(b"nonsense").is_err());
        let dir = std::env::temp_dir().join(format!("vins_voc_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("voc.bin");
        voc.save(&path).unwrap();
        assert_eq!(Vocabulary::load(&path).unwrap(), voc);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn degenerate_training_inputs() {
        assert!(Vocabulary::train(&[], &VocabularyOptions::default()).is_err());
        let d = Descriptor([1, 2, 3, 4]);
        let bad = VocabularyOptions {
            branching: 1,
            ..Default::default()
        };
        assert!(Vocabulary::train(&[vec![d]], &bad).is_err());
        // Many identical descriptors: one word, no endless splitting.
        let voc = Vocabulary::train(&[vec![d; 50]], &VocabularyOptions::default()).unwrap();
        assert_eq!(voc.num_words(), 1);
        assert_eq!(voc.word(&d), 0);
        // A single training image: every idf is ln(1) = 0 and vectors are empty.
        assert!(voc.transform(&[d]).is_empty());
    }
}
