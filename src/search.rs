//! The server's search index: `laban::Index` in memory, built from the metadata store's
//! `score_tokens` rows and kept current by comparing the store's [`ScoreStamp`] before each search.
//! Any number of server processes each keep their own copy; the store is the one truth, so a score
//! a worker on another machine wrote is found by every server's next search.

use std::collections::HashMap;
use std::sync::{Arc, RwLock};

use laban::query::{FilterKey, Query};
use laban::{Hit, Index, Tokens};
use store::{MotionFilter, ScoreStamp, Store, StoreError};
use tokio::sync::Mutex;
use uuid::Uuid;

/// What the index holds, and which write of each motion's tokens.
#[derive(Debug, Default)]
struct Loaded {
    index: Index,
    seqs: HashMap<Uuid, i64>,
    stamp: ScoreStamp,
}

/// Cheap to clone; one per process.
#[derive(Debug, Clone, Default)]
pub struct SearchIndex {
    loaded: Arc<RwLock<Loaded>>,
    /// One refresh at a time; searches that arrive meanwhile wait for it rather than repeat it.
    refreshing: Arc<Mutex<()>>,
}

/// Why a search failed (never the query: that is checked before).
#[derive(Debug, thiserror::Error)]
pub enum SearchError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("the search task failed: {0}")]
    Task(String),
}

impl SearchIndex {
    /// Brings the index up to the store: loads added and replaced scores, drops removed ones.
    /// Costs one small query when nothing changed. Returns the number of live scores.
    pub async fn refresh(&self, store: &Store) -> Result<usize, SearchError> {
        let _one = self.refreshing.lock().await;
        let stamp = store.score_stamp().await?;
        {
            let l = self.read();
            if l.stamp == stamp {
                return Ok(l.index.len());
            }
        }
        let seqs = store.score_seqs().await?;
        let (stale, gone): (Vec<Uuid>, Vec<Uuid>) = {
            let l = self.read();
            let now: HashMap<Uuid, i64> = seqs.iter().copied().collect();
            (
                seqs.iter()
                    .filter(|(id, seq)| l.seqs.get(id) != Some(seq))
                    .map(|(id, _)| *id)
                    .collect(),
                l.seqs
                    .keys()
                    .filter(|id| !now.contains_key(id))
                    .copied()
                    .collect(),
            )
        };
        let rows = store.score_tokens(&stale).await?;
        // Decoding and inserting is CPU work: off the async threads, then swapped in.
        let loaded = self.loaded.clone();
        let count = tokio::task::spawn_blocking(move || {
            let decoded: Vec<(Uuid, i64, Result<Tokens, laban::TokensError>)> = rows
                .into_iter()
                .map(|(id, seq, bytes)| (id, seq, Tokens::decode(&bytes)))
                .collect();
            let mut l = loaded.write().unwrap_or_else(|p| p.into_inner());
            for id in gone {
                l.index.remove(id.as_u128());
                l.seqs.remove(&id);
            }
            for (id, seq, tokens) in decoded {
                match tokens {
                    Ok(t) => l.index.insert(id.as_u128(), t),
                    Err(e) => {
                        // A row this build cannot read is left out of search, not fatal to it.
                        tracing::warn!(motion = %id, error = %e, "unreadable score tokens; motion not searchable");
                        l.index.remove(id.as_u128());
                    }
                }
                l.seqs.insert(id, seq);
            }
            l.stamp = stamp;
            l.index.len()
        })
        .await
        .map_err(|e| SearchError::Task(e.to_string()))?;
        Ok(count)
    }

    fn read(&self) -> std::sync::RwLockReadGuard<'_, Loaded> {
        self.loaded.read().unwrap_or_else(|p| p.into_inner())
    }

    /// Runs a checked query: refreshes, applies the metadata filters, searches on the blocking pool.
    /// Returns the hits and the number of scores searched.
    pub async fn search(&self, store: &Store, q: Query) -> Result<(Vec<Hit>, usize), SearchError> {
        self.refresh(store).await?;
        let filter = motion_filter(&q);
        let allowed: Option<std::collections::HashSet<u128>> = if filter.is_empty() {
            None
        } else {
            Some(
                store
                    .motions_matching(&filter)
                    .await?
                    .into_iter()
                    .map(|id| id.as_u128())
                    .collect(),
            )
        };
        let loaded = self.loaded.clone();
        tokio::task::spawn_blocking(move || {
            let l = loaded.read().unwrap_or_else(|p| p.into_inner());
            let allow = allowed.as_ref().map(|set| move |k: u128| set.contains(&k));
            let hits = match &allow {
                Some(f) => l.index.search(&q, Some(f)),
                None => l.index.search(&q, None),
            };
            (hits, l.index.len())
        })
        .await
        .map_err(|e| SearchError::Task(e.to_string()))
    }
}

/// The query's `@where` conditions as a store filter (the last of a repeated key wins).
fn motion_filter(q: &Query) -> MotionFilter {
    let mut f = MotionFilter::default();
    for c in &q.filters {
        let v = Some(c.value.clone());
        match c.key {
            FilterKey::Performer => f.performer = v,
            FilterKey::Work => f.work = v,
            FilterKey::Tradition => f.tradition = v,
            FilterKey::DateFrom => f.date_from = v,
            FilterKey::DateTo => f.date_to = v,
        }
    }
    f
}
