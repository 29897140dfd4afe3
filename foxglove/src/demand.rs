//! Which channels need a DDS reader: those someone subscribes to. A reader costs the run even
//! when nobody looks (each best-effort reader is one more datagram per sample for its writer), so
//! the bridge opens one when the first subscriber of its channel arrives and closes it when the
//! last one leaves. The subscribers are the clients (as the server reports their subscribe and
//! unsubscribe events, a disconnection being one unsubscribe per channel) and the bridge itself
//! (it reads the status to learn the players). Pure bookkeeping: events in, reader changes out,
//! no I/O.

use std::collections::{BTreeMap, BTreeSet};

/// Who subscribes to a channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Subscriber {
    /// The bridge, for its own use (the status).
    Bridge,
    /// A client of the server, by its id.
    Client(u32),
}

/// What the shell must do to a channel's reader.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Change<K> {
    /// Create the channel's reader: its first subscriber arrived.
    Open(K),
    /// Drop the channel's reader: its last subscriber left.
    Close(K),
}

/// The subscribers of each channel `K`.
#[derive(Debug)]
pub struct Demand<K> {
    subscribers: BTreeMap<K, BTreeSet<Subscriber>>,
}

impl<K> Default for Demand<K> {
    fn default() -> Self {
        Demand { subscribers: BTreeMap::new() }
    }
}

impl<K: Ord + Copy> Demand<K> {
    /// `who` subscribes to `channel`: [`Change::Open`] if it is the channel's first subscriber
    /// (a second subscription of the same subscriber changes nothing).
    pub fn subscribe(&mut self, who: Subscriber, channel: K) -> Option<Change<K>> {
        let subs = self.subscribers.entry(channel).or_default();
        (subs.insert(who) && subs.len() == 1).then_some(Change::Open(channel))
    }

    /// `who` unsubscribes from `channel`: [`Change::Close`] if it was the channel's last
    /// subscriber (an unsubscription of one who did not subscribe changes nothing).
    pub fn unsubscribe(&mut self, who: Subscriber, channel: K) -> Option<Change<K>> {
        let subs = self.subscribers.get_mut(&channel)?;
        if !subs.remove(&who) || !subs.is_empty() {
            return None;
        }
        self.subscribers.remove(&channel);
        Some(Change::Close(channel))
    }

    /// Whether `channel` needs a reader (it has a subscriber).
    pub fn wanted(&self, channel: &K) -> bool {
        self.subscribers.contains_key(channel)
    }

    /// The channels that need a reader, in order.
    pub fn channels(&self) -> impl Iterator<Item = &K> {
        self.subscribers.keys()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use Subscriber::{Bridge, Client};

    #[test]
    fn a_reader_opens_with_the_first_subscriber_and_closes_with_the_last() {
        let mut d = Demand::default();
        assert!(!d.wanted(&7));
        assert_eq!(d.subscribe(Client(1), 7), Some(Change::Open(7)));
        assert_eq!(d.subscribe(Client(2), 7), None);
        assert_eq!(d.subscribe(Client(1), 7), None, "a repeated subscription");
        assert!(d.wanted(&7));
        assert_eq!(d.unsubscribe(Client(1), 7), None, "client 2 still watches");
        assert_eq!(d.unsubscribe(Client(1), 7), None, "already gone");
        assert_eq!(d.unsubscribe(Client(2), 7), Some(Change::Close(7)));
        assert!(!d.wanted(&7));
        assert_eq!(d.channels().count(), 0);
        // And again, from nothing.
        assert_eq!(d.subscribe(Client(3), 7), Some(Change::Open(7)));
    }

    #[test]
    fn nobody_subscribed_nothing_changes() {
        let mut d = Demand::<u64>::default();
        assert_eq!(d.unsubscribe(Client(1), 3), None);
        assert_eq!(d.subscribe(Client(1), 4), Some(Change::Open(4)));
        assert_eq!(d.unsubscribe(Client(2), 4), None, "client 2 never subscribed to 4");
        assert_eq!(d.unsubscribe(Client(1), 3), None);
        assert_eq!(d.channels().copied().collect::<Vec<_>>(), vec![4]);
    }

    #[test]
    fn the_bridges_own_subscription_outlives_every_client() {
        let mut d = Demand::default();
        assert_eq!(d.subscribe(Bridge, 1), Some(Change::Open(1)));
        assert_eq!(d.subscribe(Client(5), 1), None);
        assert_eq!(d.subscribe(Client(5), 2), Some(Change::Open(2)));
        // Client 5 disconnects: the server unsubscribes it from each of its channels.
        assert_eq!(d.unsubscribe(Client(5), 1), None);
        assert_eq!(d.unsubscribe(Client(5), 2), Some(Change::Close(2)));
        assert!(d.wanted(&1) && !d.wanted(&2));
    }

    #[test]
    fn channels_are_counted_each_on_its_own() {
        let mut d = Demand::default();
        let mut changes = Vec::new();
        for c in 1..=3 {
            for k in [10u64, 20, 30] {
                changes.extend(d.subscribe(Client(c), k));
            }
        }
        assert_eq!(changes, vec![Change::Open(10), Change::Open(20), Change::Open(30)]);
        changes.clear();
        for c in 1..=3 {
            changes.extend(d.unsubscribe(Client(c), 20));
        }
        changes.extend(d.unsubscribe(Client(2), 10));
        assert_eq!(changes, vec![Change::Close(20)]);
        assert_eq!(d.channels().copied().collect::<Vec<_>>(), vec![10, 30]);
    }
}
