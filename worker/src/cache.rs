//! A least-recently-used cache bounded by bytes, for wind records, wind models and modal wind loads.
//!
//! A wind record of the paper's case is tens of megabytes and is shared by every speed and vehicle of its
//! (wind group, gust, record); the scheduler prefers to send a worker jobs whose record it holds, and this
//! cache decides what it holds. Values are shared (`Arc`), so an entry evicted while a simulation still
//! uses it stays alive until that simulation ends.

use std::collections::HashMap;
use std::hash::Hash;
use std::sync::Arc;

/// Something whose memory footprint is known.
pub trait ByteSize {
    fn byte_size(&self) -> usize;
}

impl<T> ByteSize for Vec<T> {
    fn byte_size(&self) -> usize {
        self.len() * std::mem::size_of::<T>()
    }
}

/// LRU cache holding at most `capacity` bytes of values.
pub struct LruCache<K, V> {
    capacity: usize,
    used: usize,
    tick: u64,
    map: HashMap<K, (Arc<V>, u64)>,
}

impl<K: Hash + Eq + Clone, V: ByteSize> LruCache<K, V> {
    pub fn new(capacity_bytes: usize) -> Self {
        LruCache {
            capacity: capacity_bytes,
            used: 0,
            tick: 0,
            map: HashMap::new(),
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

    /// Inserts a value, evicting least-recently-used entries until it fits. A value larger than the
    /// whole capacity is returned but not kept.
    pub fn insert(&mut self, key: K, value: V) -> Arc<V> {
        let size = value.byte_size();
        let value = Arc::new(value);
        if let Some((old, _)) = self.map.remove(&key) {
            self.used -= old.byte_size();
        }
        if size > self.capacity {
            return value;
        }
        while self.used + size > self.capacity {
            let Some(oldest) = self
                .map
                .iter()
                .min_by_key(|(_, (_, t))| *t)
                .map(|(k, _)| k.clone())
            else {
                break;
            };
            if let Some((v, _)) = self.map.remove(&oldest) {
                self.used -= v.byte_size();
            }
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

    /// Bytes held.
    pub fn used_bytes(&self) -> usize {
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
