//! A least-recently-used cache bounded by bytes, for wind records, wind models and modal wind loads.
//!
//! A wind record of the paper's case is tens of megabytes and is shared by every speed and vehicle of its
//! (wind group, gust, record); the scheduler prefers to send a worker jobs whose record it holds, and this
//! cache decides what it holds. Values are shared (`Arc`), so an entry evicted while a simulation still
//! uses it stays alive until that simulation ends.

use std::collections::HashMap;
use std::hash::Hash;
use std::sync::{Arc, Weak};

/// Something whose memory footprint is known.
pub trait ByteSize {
    fn byte_size(&self) -> usize;
}

impl<T> ByteSize for Vec<T> {
    fn byte_size(&self) -> usize {
        self.len() * std::mem::size_of::<T>()
    }
}

/// LRU cache holding at most `capacity` bytes of values, counting evicted values that someone still
/// holds (a running job's record) until they are dropped: the bound is on the memory the values take,
/// not only on what the map keeps.
pub struct LruCache<K, V> {
    capacity: usize,
    used: usize,
    tick: u64,
    map: HashMap<K, (Arc<V>, u64)>,
    /// Evicted values still held elsewhere, with their sizes (counted in `used` while alive).
    evicted_held: Vec<(Weak<V>, usize)>,
}

impl<K: Hash + Eq + Clone, V: ByteSize> LruCache<K, V> {
    pub fn new(capacity_bytes: usize) -> Self {
        LruCache {
            capacity: capacity_bytes,
            used: 0,
            tick: 0,
            map: HashMap::new(),
            evicted_held: Vec::new(),
        }
    }

    /// Stops counting evicted values that have since been dropped.
    fn forget_dropped(&mut self) {
        let mut freed = 0;
        self.evicted_held.retain(|(w, size)| {
            let alive = w.strong_count() > 0;
            if !alive {
                freed += size;
            }
            alive
        });
        self.used -= freed;
    }

    /// Removes an entry; a value still held elsewhere stays counted until it is dropped.
    fn evict(&mut self, key: &K) {
        if let Some((v, _)) = self.map.remove(key) {
            let size = v.byte_size();
            if Arc::strong_count(&v) > 1 {
                self.evicted_held.push((Arc::downgrade(&v), size));
            } else {
                self.used -= size;
            }
        }
    }

    /// The value for `key`, marking it recently used.
    pub fn get(&mut self, key: &K) -> Option<Arc<V>> {
        self.tick += 1;
        let tick = self.tick;
        self.map.get_mut(key).map(|(v, t)| {
            *t = tick;
            v.clone()
        })
    }

    /// The value for `key`, building and inserting it on a miss.
    pub fn get_or_insert_with(&mut self, key: K, build: impl FnOnce() -> V) -> Arc<V> {
        if let Some(v) = self.get(&key) {
            return v;
        }
        self.insert(key, build())
    }

    /// Inserts a value, evicting least-recently-used entries that no one else holds until it fits
    /// (evicting a value a running job still holds would free nothing, and the next job of that
    /// record would build it again). A value larger than the whole capacity is returned but not kept.
    pub fn insert(&mut self, key: K, value: V) -> Arc<V> {
        let size = value.byte_size();
        let value = Arc::new(value);
        self.evict(&key);
        self.forget_dropped();
        if size > self.capacity {
            return value;
        }
        while self.used + size > self.capacity {
            let Some(oldest) = self
                .map
                .iter()
                .filter(|(_, (v, _))| Arc::strong_count(v) == 1)
                .min_by_key(|(_, (_, t))| *t)
                .map(|(k, _)| k.clone())
            else {
                // Everything kept is in use: evicting it would free nothing. The new value is kept
                // over the bound until jobs let go of the others.
                break;
            };
            self.evict(&oldest);
        }
        self.tick += 1;
        self.used += size;
        self.map.insert(key, (value.clone(), self.tick));
        value
    }

    /// Keys currently held (e.g. the wind records a worker reports when it asks for work).
    pub fn keys(&self) -> impl Iterator<Item = &K> {
        self.map.keys()
    }

    pub fn len(&self) -> usize {
        self.map.len()
    }

    pub fn is_empty(&self) -> bool {
        self.map.is_empty()
    }

    /// Bytes the values take: those kept, and evicted ones still held elsewhere.
    pub fn used_bytes(&mut self) -> usize {
        self.forget_dropped();
        self.used
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn evicts_least_recently_used_within_budget() {
        let mut c: LruCache<u32, Vec<u8>> = LruCache::new(300);
        c.insert(1, vec![0; 100]);
        c.insert(2, vec![0; 100]);
        c.insert(3, vec![0; 100]);
        assert!(c.get(&1).is_some()); // 2 is now the oldest
        c.insert(4, vec![0; 100]);
        assert!(c.get(&2).is_none());
        assert_eq!(c.len(), 3);
        assert_eq!(c.used_bytes(), 300);
        // Replacing a key accounts for the old value.
        c.insert(4, vec![0; 50]);
        assert_eq!(c.used_bytes(), 250);
        // Too large to keep: returned, not stored.
        let big = c.insert(9, vec![0; 1000]);
        assert_eq!(big.len(), 1000);
        assert!(c.get(&9).is_none());
        assert!(c.used_bytes() <= 300);
    }

    #[test]
    fn evicts_what_no_one_holds_first() {
        let mut c: LruCache<u32, Vec<u8>> = LruCache::new(300);
        let held = c.insert(1, vec![0; 100]);
        c.insert(2, vec![0; 100]);
        c.insert(3, vec![0; 100]);
        // 1 is the oldest but a job still holds it: 2 goes instead.
        c.insert(4, vec![0; 100]);
        assert!(c.get(&1).is_some());
        assert!(c.get(&2).is_none());
        assert_eq!(c.used_bytes(), 300);
        // When everything kept is in use, nothing is evicted: the new value is kept over the bound
        // and the next insertion, once jobs let go, brings the total back under it.
        let others: Vec<_> = [3, 4].iter().map(|k| c.get(k)).collect();
        c.insert(5, vec![0; 100]);
        assert_eq!(c.len(), 4);
        assert_eq!(c.used_bytes(), 400);
        drop(others);
        c.insert(6, vec![0; 100]);
        assert_eq!(c.used_bytes(), 300);
        assert!(c.get(&1).is_some(), "still held");
        drop(held);
    }

    #[test]
    fn evicted_values_count_until_their_holder_drops_them() {
        let mut c: LruCache<u32, Vec<u8>> = LruCache::new(250);
        let a = c.insert(1, vec![0; 100]);
        c.insert(2, vec![0; 100]);
        // Re-inserting 1 while a job holds the old value: the old one still counts, so 2 makes room.
        c.insert(1, vec![0; 100]);
        assert_eq!(c.used_bytes(), 200);
        assert!(c.get(&2).is_none());
        drop(a);
        assert_eq!(c.used_bytes(), 100);
    }

    #[test]
    fn builds_once_and_shares() {
        let mut c: LruCache<&str, Vec<f32>> = LruCache::new(1 << 20);
        let mut builds = 0;
        let a = c.get_or_insert_with("rec0", || {
            builds += 1;
            vec![1.0; 10]
        });
        let b = c.get_or_insert_with("rec0", || {
            builds += 1;
            vec![2.0; 10]
        });
        assert_eq!(builds, 1);
        assert!(Arc::ptr_eq(&a, &b));
        assert_eq!(c.keys().count(), 1);
    }
}
