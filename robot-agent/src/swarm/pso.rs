//! The noise-resistant PSO of SPEC §5, in one screen: the ring neighbourhood,
//! the best of a neighbourhood, the initial particle, the velocity and position
//! update, and the personal-best rule. Everything else in [`super`] is when
//! these run and for which particles.

use protocol::seed::{self, Stream};
use protocol::ParticleId;
use rand::Rng;

use super::held::Particle;
use super::params::{PsoParams, Topology};
use super::schedule::JobKind;

/// The ring neighbourhood of particle i: {i−1, i, i+1} mod Np, in that order.
pub fn neighbourhood(population: u32, i: u32) -> [u32; 3] {
    [(i + population - 1) % population, i, (i + 1) % population]
}

/// The particles whose bests particle i's move may use, in the order that
/// breaks ties (the first of equal bests wins): the ring's three, or with
/// `global` (and `range`, whose neighbours are only known at a move: every
/// particle may be one) all of 0..Np.
pub fn neighbours(params: &PsoParams, i: u32) -> Neighbours {
    match params.topology {
        Topology::Ring => Neighbours::Ring(neighbourhood(params.population, i), 0),
        Topology::Global | Topology::Range => Neighbours::All(0..params.population),
    }
}

/// How many distinct particles [`neighbours`] gives, the same for every
/// particle: the ring's three (fewer in a population under 3), or all.
pub fn neighbourhood_size(params: &PsoParams) -> usize {
    match params.topology {
        Topology::Ring => params.population.min(3) as usize,
        Topology::Global | Topology::Range => params.population as usize,
    }
}

/// The iterator of [`neighbours`].
#[derive(Debug, Clone)]
pub enum Neighbours {
    /// The ring's three, and how many of them are out.
    Ring([u32; 3], usize),
    /// Every particle.
    All(std::ops::Range<u32>),
}

impl Iterator for Neighbours {
    type Item = u32;
    fn next(&mut self) -> Option<u32> {
        match self {
            Neighbours::Ring(ids, n) => {
                let j = ids.get(*n).copied();
                *n += 1;
                j
            }
            Neighbours::All(r) => r.next(),
        }
    }
}

/// The best personal best among `ids` (the first of equal ones), or `None` if
/// `lookup` does not know one of them yet.
pub(super) fn best_of<'a>(
    ids: impl IntoIterator<Item = u32>,
    lookup: impl FnMut(u32) -> Option<(&'a [f64], f64)>,
) -> Option<(Vec<f64>, f64)> {
    best_ref(ids, lookup).map(|(p, f)| (p.to_vec(), f))
}

/// [`best_of`], borrowed.
pub(super) fn best_ref<'a>(
    ids: impl IntoIterator<Item = u32>,
    mut lookup: impl FnMut(u32) -> Option<(&'a [f64], f64)>,
) -> Option<(&'a [f64], f64)> {
    let mut best: Option<(&[f64], f64)> = None;
    for j in ids {
        let (pos, fit) = lookup(j)?;
        if best.is_none_or(|(_, f)| fit > f) {
            best = Some((pos, fit));
        }
    }
    best
}

/// A particle at the start of a run (SPEC §5, iteration 1): position and
/// velocity uniform in the initial range and in ±vmax, from the particle's own
/// stream, and no personal best yet.
pub fn initial(params: &PsoParams, seed: u64, id: ParticleId) -> Particle {
    let mut rng = seed::rng(seed, Stream::ParticleInit, &[id as u64]);
    let position: Vec<f64> = (0..params.dim)
        .map(|_| rng.random_range(params.init_lo..params.init_hi))
        .collect();
    let velocity = (0..params.dim)
        .map(|_| rng.random_range(-params.vmax..params.vmax))
        .collect();
    Particle {
        id,
        best_position: position.clone(),
        position,
        velocity,
        best_fitness: f64::NEG_INFINITY,
        best_evaluations: 0,
        evaluations: 0,
    }
}

/// The velocity and position update of SPEC §5 for iteration `it`:
/// v ← w·v + wp·r1·(pbest − x) + wn·r2·(nbest − x), clamped to ±vmax, then
/// x ← x + v (positions are not clamped); r1, r2 fresh per term and dimension
/// from the particle's stream for `it`.
pub fn move_particle(pr: &PsoParams, seed: u64, p: &mut Particle, nbest: &[f64], it: u32) {
    let ids = [p.id as u64, it as u64];
    let dim = pr.dim;
    // One length check here instead of four per dimension.
    let (velocity, position) = (&mut p.velocity[..dim], &mut p.position[..dim]);
    let (best, nbest) = (&p.best_position[..dim], &nbest[..dim]);
    seed::unit_pairs(seed, Stream::ParticleMove, &ids, dim, |d, r1, r2| {
        let v = pr.inertia * velocity[d]
            + pr.personal_weight * r1 * (best[d] - position[d])
            + pr.neighbour_weight * r2 * (nbest[d] - position[d]);
        velocity[d] = v.clamp(-pr.vmax, pr.vmax);
        position[d] += velocity[d];
    });
}

/// The personal-best rule of SPEC §5 for one evaluation of `p` of `kind` with
/// fitness `f`: a re-evaluation of the personal best joins the running mean of
/// all its evaluations; a new position replaces the personal best when its
/// single evaluation beats that mean (or when there is none yet).
pub fn personal_best(p: &mut Particle, kind: JobKind, f: f64) {
    match kind {
        JobKind::PersonalBest => {
            p.best_evaluations += 1;
            p.best_fitness += (f - p.best_fitness) / p.best_evaluations as f64;
        }
        JobKind::Position => {
            if p.best_evaluations == 0 || f > p.best_fitness {
                p.best_position.clone_from(&p.position);
                p.best_fitness = f;
                p.best_evaluations = 1;
            }
        }
    }
}
