//! One generational slot map for both block kinds: values in `Vec` slots, removed slots reused
//! with a bumped generation so that stale ids are detected.

/// A typed handle into a [`SlotMap`]: a slot index and the generation it was issued for.
pub(crate) trait SlotId: Copy {
    /// The id of `index` at `generation`.
    fn from_parts(index: u32, generation: u32) -> Self;
    /// The slot index.
    fn slot(self) -> u32;
    /// The generation it was issued for.
    fn generation(self) -> u32;
}

#[derive(Debug, Clone)]
struct Slot<T> {
    generation: u32,
    value: Option<T>,
}

/// Values addressed by generational ids `K`.
#[derive(Debug, Clone)]
pub(crate) struct SlotMap<K, T> {
    slots: Vec<Slot<T>>,
    free: Vec<u32>,
    len: usize,
    _id: std::marker::PhantomData<K>,
}

impl<K, T> Default for SlotMap<K, T> {
    fn default() -> Self {
        Self {
            slots: Vec::new(),
            free: Vec::new(),
            len: 0,
            _id: std::marker::PhantomData,
        }
    }
}

impl<K: SlotId, T> SlotMap<K, T> {
    /// Reserves room for `additional` more values.
    pub fn reserve(&mut self, additional: usize) {
        self.slots
            .reserve(additional.saturating_sub(self.free.len()));
    }

    /// Stores `value` in a free slot (bumping its generation) or a new one.
    pub fn insert(&mut self, value: T) -> K {
        self.len += 1;
        match self.free.pop() {
            Some(index) => {
                let slot = &mut self.slots[index as usize];
                slot.generation += 1;
                slot.value = Some(value);
                K::from_parts(index, slot.generation)
            }
            None => {
                self.slots.push(Slot {
                    generation: 0,
                    value: Some(value),
                });
                K::from_parts((self.slots.len() - 1) as u32, 0)
            }
        }
    }

    /// Removes and returns the value of `id` (`None` if the id is stale or unknown).
    pub fn remove(&mut self, id: K) -> Option<T> {
        let slot = self.slots.get_mut(id.slot() as usize)?;
        if slot.generation != id.generation() {
            return None;
        }
        let value = slot.value.take()?;
        self.free.push(id.slot());
        self.len -= 1;
        Some(value)
    }

    /// The value of `id`, if live.
    #[inline]
    pub fn get(&self, id: K) -> Option<&T> {
        let slot = self.slots.get(id.slot() as usize)?;
        if slot.generation == id.generation() {
            slot.value.as_ref()
        } else {
            None
        }
    }

    /// The value of `id`, if live.
    #[inline]
    pub fn get_mut(&mut self, id: K) -> Option<&mut T> {
        let slot = self.slots.get_mut(id.slot() as usize)?;
        if slot.generation == id.generation() {
            slot.value.as_mut()
        } else {
            None
        }
    }

    /// Live ids and values, in slot order.
    pub fn iter(&self) -> impl Iterator<Item = (K, &T)> + '_ {
        self.slots.iter().enumerate().filter_map(|(i, s)| {
            s.value
                .as_ref()
                .map(|v| (K::from_parts(i as u32, s.generation), v))
        })
    }

    /// Live values, mutable, in slot order.
    pub fn values_mut(&mut self) -> impl Iterator<Item = &mut T> + '_ {
        self.slots.iter_mut().filter_map(|s| s.value.as_mut())
    }

    /// Generation and value (if live) of every slot, in slot order.
    pub fn slots(&self) -> impl Iterator<Item = (u32, Option<&T>)> + '_ {
        self.slots.iter().map(|s| (s.generation, s.value.as_ref()))
    }

    /// Number of live values.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Number of slots, live or free (an upper bound of every slot index).
    pub fn num_slots(&self) -> usize {
        self.slots.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Clone, Copy, PartialEq)]
    struct Id(u32, u32);
    impl SlotId for Id {
        fn from_parts(index: u32, generation: u32) -> Self {
            Id(index, generation)
        }
        fn slot(self) -> u32 {
            self.0
        }
        fn generation(self) -> u32 {
            self.1
        }
    }

    #[test]
    fn stale_ids_are_detected_and_slots_reused() {
        let mut map = SlotMap::<Id, &str>::default();
        let a = map.insert("a");
        let b = map.insert("b");
        assert_eq!(map.remove(a), Some("a"));
        assert_eq!(map.remove(a), None);
        let c = map.insert("c");
        assert_eq!(c, Id(0, 1));
        assert_eq!(map.get(a), None);
        assert_eq!(map.get(c), Some(&"c"));
        assert_eq!(map.len(), 2);
        let ids: Vec<Id> = map.iter().map(|(id, _)| id).collect();
        assert_eq!(ids, vec![c, b]);
    }
}
