// nash patch (PATCHES.md, 12): a best-effort sample sent from the writing thread.
//
// A DataWriter's samples are normally put on the wire by the participant's event
// loop: `write` stores the sample, rings the writer's doorbell, and the event loop
// thread wakes up, builds the RTPS message and sends it. For a best-effort user
// writer whose readers are all reached by unicast, nothing in that path needs the
// event loop: there is no reliability state, no heartbeat, no repair. The Writer
// (event loop) then publishes a `DirectRoute` in the writer's send buffer, and
// `write` builds the same datagram (INFO_TS when stamped, one DATA to
// ENTITYID_UNKNOWN, as the aggregated path builds a batch of one) and sends it on
// a duplicate of the participant's unicast socket itself: one thread hand-over
// fewer per sample.
//
// The Writer withdraws the route whenever it could not reproduce the event loop's
// send exactly: reliable or built-in writers, security, pull mode, stateless
// writers, a reader in this participant (delivered locally by the event loop), a
// reader reached by multicast, extra destinations, or a sample that would need
// fragmenting. Samples already waiting for the event loop are sent by it first
// (`WriterSendBuffer::admit_direct`), so the order on the wire is the order of
// the writes.

use std::net::{SocketAddr, UdpSocket};

#[allow(unused_imports)]
use log::{debug, trace};
use speedy::Endianness;

use crate::{
  rtps::MessageBuilder,
  structure::{cache_change::CacheChange, guid::EntityId, guid::GUID},
};

/// Where and how a DataWriter sends its best-effort samples itself.
pub(crate) struct DirectRoute {
  /// A duplicate of the participant's unicast sender socket (non-blocking, as the
  /// original: a full kernel buffer drops the datagram, the best-effort default).
  pub socket: UdpSocket,
  /// One unicast address per matched reader route, deduplicated.
  pub destinations: Vec<SocketAddr>,
  pub endianness: Endianness,
  /// Samples above this size are fragmented, by the event loop.
  pub max_payload: usize,
}

impl DirectRoute {
  /// Builds the datagram of `cc`, as the Writer's aggregated push path builds
  /// a batch of one sample, and sends it to every destination.
  pub fn send(&self, cc: &CacheChange, writer_guid: GUID) {
    let mut builder = MessageBuilder::new();
    if let Some(ts) = cc.write_options.source_timestamp() {
      builder = builder.ts_msg(self.endianness, Some(ts));
    }
    let message = builder
      .data_msg(cc, EntityId::UNKNOWN, writer_guid, self.endianness, None)
      .add_header_and_build(writer_guid.prefix);
    let buffer = match message.write_to_vec_fast(self.endianness) {
      Ok(b) => b,
      Err(e) => {
        debug!("direct send: could not serialize the RTPS message: {e:?}");
        return;
      }
    };
    for destination in &self.destinations {
      if let Err(e) = self.socket.send_to(&buffer, destination) {
        // WouldBlock: the kernel buffer is full; best effort drops the datagram.
        trace!("direct send to {destination}: {e}");
      }
    }
  }
}
