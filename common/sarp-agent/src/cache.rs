//! The [`Planner`]: measured detector rates, the model configuration and the cache of solved
//! policies, shared by every task of a process (the evaluation's trials, the policy service's
//! tasks).
//!
//! A policy is solved once per (map, quantised target rates, start waypoint), by whichever
//! thread asks first; others wait for it. The cache is an LRU with a size cap, because a
//! policy service runs for months over maps and starts that a user keeps adding.

use crate::error::AgentError;
use crate::model::{solve_model, waypoint_graph, DetectorRates, ModelConfig, Solved};
use sarp_pomdp::target_search::TargetSearchParams;
use sarp_world::SearchMap;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// How many solved policies a [`Planner`] keeps by default.
pub const DEFAULT_POLICY_CACHE_CAP: usize = 512;

type PolicyKey = (String, u32, u32, usize);
type Slot = Arc<Mutex<Option<Arc<Solved>>>>;

/// Totals of the offline solves done so far.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SolveStats {
    pub solves: usize,
    pub seconds: f64,
    /// Policies dropped from the cache to stay under its cap.
    pub evicted: usize,
}

/// An LRU map from policy keys to (possibly still being solved) policies.
#[derive(Debug)]
pub struct PolicyCache {
    cap: usize,
    inner: Mutex<CacheInner>,
}

#[derive(Debug, Default)]
struct CacheInner {
    slots: HashMap<PolicyKey, (Slot, u64)>,
    clock: u64,
    evicted: usize,
}

impl PolicyCache {
    /// A cache holding at most `cap` policies (at least 1).
    pub fn new(cap: usize) -> Self {
        Self {
            cap: cap.max(1),
            inner: Mutex::new(CacheInner::default()),
        }
    }

    /// The slot of `key`, created if missing, marked as most recently used; evicts the least
    /// recently used other key when over the cap. A task holding an evicted policy keeps it
    /// (it is reference counted); a later task solves it again.
    fn slot(&self, key: PolicyKey) -> (Slot, usize) {
        let mut inner = self.inner.lock().unwrap_or_else(|e| e.into_inner());
        inner.clock += 1;
        let now = inner.clock;
        let slot = {
            let entry = inner
                .slots
                .entry(key.clone())
                .or_insert_with(|| (Slot::default(), now));
            entry.1 = now;
            entry.0.clone()
        };
        while inner.slots.len() > self.cap {
            let oldest = inner
                .slots
                .iter()
                .filter(|(k, _)| **k != key)
                .min_by_key(|(_, (_, t))| *t)
                .map(|(k, _)| k.clone());
            match oldest {
                Some(k) => {
                    inner.slots.remove(&k);
                    inner.evicted += 1;
                }
                None => break,
            }
        }
        (slot, inner.evicted)
    }

    /// How many policies are held now.
    pub fn len(&self) -> usize {
        self.inner
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .slots
            .len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Rates, model configuration and policy cache: what a process needs to plan searches.
#[derive(Debug)]
pub struct Planner {
    pub rates: DetectorRates,
    pub config: ModelConfig,
    cache: PolicyCache,
    stats: Mutex<SolveStats>,
}

impl Planner {
    pub fn new(
        rates: DetectorRates,
        config: ModelConfig,
        cache_cap: usize,
    ) -> Result<Self, AgentError> {
        config.validate()?;
        Ok(Self {
            rates,
            config,
            cache: PolicyCache::new(cache_cap),
            stats: Mutex::new(SolveStats::default()),
        })
    }

    /// The quantised rates of a target class (see [`DetectorRates::quantised`]).
    pub fn quantised_rates(&self, label: &str) -> (u32, u32) {
        self.rates.quantised(label)
    }

    /// The model parameters of a class on a map, robot starting at `start`.
    pub fn params<M: SearchMap + ?Sized>(
        &self,
        waypoints: &M,
        q: (u32, u32),
        start: usize,
    ) -> TargetSearchParams {
        self.config.params(waypoints, q, start)
    }

    /// The solved POMDP for (map, quantised rates, start), from the cache or solved now.
    /// `map` names the map (a floor plan, a building) and must identify `waypoints` uniquely.
    pub fn policy<M: SearchMap + ?Sized>(
        &self,
        map: &str,
        waypoints: &M,
        q: (u32, u32),
        start: usize,
    ) -> Result<Arc<Solved>, AgentError> {
        if start >= waypoints.len() {
            return Err(AgentError::Waypoint {
                waypoint: start,
                waypoints: waypoints.len(),
            });
        }
        self.cached((map.to_string(), q.0, q.1, start), || {
            let graph = waypoint_graph(waypoints, map)?;
            let params = self.params(waypoints, q, start);
            solve_model(&graph, params, &[], map, &self.config.solve)
        })
    }

    fn cached(
        &self,
        key: PolicyKey,
        solve: impl FnOnce() -> Result<Solved, AgentError>,
    ) -> Result<Arc<Solved>, AgentError> {
        let (slot, evicted) = self.cache.slot(key);
        let mut guard = slot.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(s) = guard.as_ref() {
            return Ok(s.clone());
        }
        let t0 = Instant::now();
        let solved = Arc::new(solve()?);
        {
            let mut st = self.stats.lock().unwrap_or_else(|e| e.into_inner());
            st.solves += 1;
            st.seconds += t0.elapsed().as_secs_f64();
            st.evicted = evicted;
        }
        *guard = Some(solved.clone());
        Ok(solved)
    }

    /// How many solves were done and how long they took, in total.
    pub fn solve_stats(&self) -> SolveStats {
        *self.stats.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// How many policies the cache holds.
    pub fn cached_policies(&self) -> usize {
        self.cache.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lru_keeps_the_cap_and_the_recent_keys() {
        let c = PolicyCache::new(2);
        let k = |i: usize| ("m".to_string(), 1, 1, i);
        c.slot(k(0));
        c.slot(k(1));
        c.slot(k(0)); // 0 is now more recent than 1
        let (_, evicted) = c.slot(k(2));
        assert_eq!(evicted, 1);
        assert_eq!(c.len(), 2);
        let inner = c.inner.lock().unwrap();
        assert!(inner.slots.contains_key(&k(0)) && inner.slots.contains_key(&k(2)));
    }
}
