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

use std::{
  net::{SocketAddr, UdpSocket},
  sync::{
    atomic::{AtomicBool, Ordering},
    Arc,
  },
};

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
  pub socket: Arc<UdpSocket>,
  /// Set while the event loop has control datagrams queued on that socket: a
  /// best-effort sample is then dropped, as the event loop's bulk path drops it,
  /// so that control keeps its priority.
  pub control_backlog: Arc<AtomicBool>,
  /// One unicast address per matched reader route, deduplicated, of the
  /// socket's address family.
  pub destinations: Vec<SocketAddr>,
  pub endianness: Endianness,
  /// Samples above this size are fragmented, by the event loop.
  pub max_payload: usize,
}

impl DirectRoute {
  /// Builds the datagram of `cc`, as the Writer's aggregated push path builds
  /// a batch of one sample, and sends it to every destination.
  pub fn send(&self, cc: &CacheChange, writer_guid: GUID) {
    if self.control_backlog.load(Ordering::SeqCst) {
      trace!("direct send: control queued on the socket; best-effort sample dropped");
      return;
    }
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

#[cfg(test)]
mod tests {
  use std::time::Duration;

  use super::*;
  use crate::{
    dds::{ddsdata::DDSData, with_key::datawriter::WriteOptions},
    messages::submessages::elements::serialized_payload::SerializedPayload,
    structure::{guid::GuidPrefix, sequence_number::SequenceNumber},
    RepresentationIdentifier,
  };

  // nash patch 12: a direct send is one RTPS datagram of this writer to each
  // destination, and nothing while control is queued on the socket.
  #[test]
  fn a_direct_send_reaches_every_destination_unless_control_is_queued() {
    let receivers: Vec<UdpSocket> = (0..2)
      .map(|_| {
        let r = UdpSocket::bind("127.0.0.1:0").unwrap();
        r.set_read_timeout(Some(Duration::from_millis(200))).unwrap();
        r
      })
      .collect();
    let route = DirectRoute {
      socket: Arc::new(UdpSocket::bind("127.0.0.1:0").unwrap()),
      control_backlog: Arc::new(AtomicBool::new(false)),
      destinations: receivers.iter().map(|r| r.local_addr().unwrap()).collect(),
      endianness: Endianness::LittleEndian,
      max_payload: 1000,
    };
    let guid = GUID::new_with_prefix_and_id(GuidPrefix::new(&[7; 12]), EntityId::MIN);
    let data = DDSData::new(SerializedPayload::new(
      RepresentationIdentifier::CDR_LE,
      vec![1, 2, 3, 4],
    ));
    let cc = CacheChange::new(guid, SequenceNumber::new(5), WriteOptions::default(), data);
    route.send(&cc, guid);
    let mut buf = [0u8; 2048];
    for r in &receivers {
      let n = r.recv(&mut buf).expect("a datagram");
      assert_eq!(&buf[..4], b"RTPS");
      assert_eq!(&buf[8..20], &[7; 12], "the writer's GUID prefix in the header");
      assert!(n > 20 + 4);
    }
    route.control_backlog.store(true, Ordering::SeqCst);
    route.send(&cc, guid);
    for r in &receivers {
      assert!(r.recv(&mut buf).is_err(), "sent while control was queued");
    }
  }
}
