//! The particles a swarm holds: [`Particle`], and [`Held`], kept in id order.

use protocol::{ParticleId, ParticleState};

/// One particle: position, velocity and personal best.
#[derive(Debug, Clone, PartialEq)]
pub struct Particle {
    /// Id (ring index).
    pub id: ParticleId,
    /// Current position x.
    pub position: Vec<f64>,
    /// Current velocity v.
    pub velocity: Vec<f64>,
    /// Personal best position.
    pub best_position: Vec<f64>,
    /// Mean fitness of all evaluations of the personal best.
    pub best_fitness: f64,
    /// Number of those evaluations.
    pub best_evaluations: u32,
    /// Evaluations of this particle so far, by every holder.
    pub evaluations: u32,
}

impl Particle {
    /// Its summary for an iteration report.
    pub fn summary(&self) -> protocol::ParticleSummary {
        protocol::ParticleSummary {
            particle: self.id,
            best_fitness: self.best_fitness,
            best_evaluations: self.best_evaluations,
            evaluations: self.evaluations,
            handed_back: false,
        }
    }

    /// Its personal best as published after `iteration`, of ownership epoch
    /// `epoch` (the publisher's id and number are the learner's to set).
    pub fn best(&self, iteration: u32, epoch: u32) -> protocol::ParticleBest {
        protocol::ParticleBest {
            iteration,
            from: 0,
            seq: 0,
            epoch,
            particle: self.id,
            position: self.best_position.clone(),
            fitness: self.best_fitness,
            evaluations: self.best_evaluations,
        }
    }

    /// The particle as its published state after `iteration` (for an adopter).
    pub fn state(&self, iteration: u32) -> ParticleState {
        ParticleState {
            iteration,
            from: 0,
            seq: 0,
            holder: 0,
            epoch: 0,
            particle: self.id,
            position: self.position.clone(),
            velocity: self.velocity.clone(),
            best_position: self.best_position.clone(),
            best_fitness: self.best_fitness,
            best_evaluations: self.best_evaluations,
            evaluations: self.evaluations,
        }
    }
}

impl From<ParticleState> for Particle {
    fn from(s: ParticleState) -> Particle {
        Particle {
            id: s.particle,
            position: s.position,
            velocity: s.velocity,
            best_position: s.best_position,
            best_fitness: s.best_fitness,
            best_evaluations: s.best_evaluations,
            evaluations: s.evaluations,
        }
    }
}

/// The particles a swarm holds, in id order. Its own block is contiguous, so a
/// particle is found at `id − first id` without a search; an adopted one is
/// found by binary search.
#[derive(Debug, Clone, PartialEq, Default)]
pub(super) struct Held(pub(super) Vec<Particle>);

impl Held {
    pub(super) fn index(&self, id: ParticleId) -> Result<usize, usize> {
        let first = self.0.first().map_or(0, |p| p.id);
        let guess = id.wrapping_sub(first) as usize;
        match self.0.get(guess) {
            Some(p) if p.id == id => Ok(guess),
            _ => self.0.binary_search_by_key(&id, |p| p.id),
        }
    }

    pub(super) fn get(&self, id: &ParticleId) -> Option<&Particle> {
        self.index(*id).ok().map(|i| &self.0[i])
    }

    pub(super) fn get_mut(&mut self, id: &ParticleId) -> Option<&mut Particle> {
        self.index(*id).ok().map(|i| &mut self.0[i])
    }

    pub(super) fn contains_key(&self, id: &ParticleId) -> bool {
        self.index(*id).is_ok()
    }

    /// Takes the particle `id` out, if held.
    pub(super) fn remove(&mut self, id: &ParticleId) -> Option<Particle> {
        self.index(*id).ok().map(|i| self.0.remove(i))
    }

    /// Adds `p`, replacing the particle held under its id.
    pub(super) fn insert(&mut self, p: Particle) {
        match self.index(p.id) {
            Ok(i) => self.0[i] = p,
            Err(i) => self.0.insert(i, p),
        }
    }

    pub(super) fn keys(&self) -> impl Iterator<Item = &ParticleId> {
        self.0.iter().map(|p| &p.id)
    }

    pub(super) fn values(&self) -> std::slice::Iter<'_, Particle> {
        self.0.iter()
    }

    pub(super) fn values_mut(&mut self) -> std::slice::IterMut<'_, Particle> {
        self.0.iter_mut()
    }

    pub(super) fn len(&self) -> usize {
        self.0.len()
    }
}
