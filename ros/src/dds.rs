//! DDS for our nodes: the participant (bound to loopback unless asked: never ros2-client's
//! default context, which uses every interface and domain 0), the domain id as ROS 2 reads it,
//! nodes without ros2-client's own rosout writer and parameter services (this crate gives every
//! node both), publishers and subscriptions with the QoS of their traffic (`nash_msgs::qos`), and
//! publish failures reported once per topic.

use std::net::{IpAddr, Ipv4Addr};

use nash_msgs::{qos, Traffic};

use crate::security::{Security, SecurityError, Strategy};
use ros2_client::{MessageTypeName, Name};
use serde::Serialize;

pub use nash_msgs::rustdds;

/// Which interfaces DDS may use.
#[derive(Debug, Clone, PartialEq)]
pub enum Network {
    /// 127.0.0.1 only (the default everywhere).
    Loopback,
    /// Only these interface addresses (multi-host runs).
    Only(Vec<IpAddr>),
}

impl Network {
    /// Parses `--dds-network`: `loopback`, or a comma-separated list of interface addresses.
    pub fn parse(s: &str) -> Result<Network, String> {
        if s == "loopback" || s == "127.0.0.1" {
            return Ok(Network::Loopback);
        }
        let addrs: Result<Vec<IpAddr>, _> = s.split(',').map(|a| a.trim().parse::<IpAddr>()).collect();
        match addrs {
            Ok(a) if !a.is_empty() => Ok(Network::Only(a)),
            _ => Err(format!("`{s}` is not `loopback` or a comma-separated list of IP addresses")),
        }
    }
}

/// The DDS domain id: `--domain-id`, else `ROS_DOMAIN_ID`, else 0. Valid range 0..=232.
pub fn domain_id(cli: Option<u16>) -> Result<u16, String> {
    let id = match cli {
        Some(d) => d,
        None => match std::env::var("ROS_DOMAIN_ID") {
            Ok(v) if !v.trim().is_empty() => {
                v.trim().parse::<u16>().map_err(|_| format!("ROS_DOMAIN_ID=`{v}` is not a domain id (0..=232)"))?
            }
            _ => 0,
        },
    };
    if id > 232 {
        return Err(format!("domain id {id} is out of range (0..=232)"));
    }
    Ok(id)
}

/// Builds the DDS participant, bound to `network` only (never ros2-client's default context, which uses every
/// interface and domain 0), secured with the enclave `security` names, and wraps it in a ros2-client context.
/// A secured participant that cannot be created is an error under the Enforce strategy and an
/// unsecured participant, with a warning, under Permissive (rcl's meaning; `nash_ros::security`):
/// `security` then becomes [`Security::Unsecured`], so that it says what the participant is.
pub fn context(domain: u16, network: &Network, security: &mut Security) -> Result<ros2_client::Context, String> {
    let builder = || {
        let b = rustdds::DomainParticipantBuilder::new(domain);
        match network {
            Network::Loopback => b.with_only_networks([IpAddr::V4(Ipv4Addr::LOCALHOST)]),
            Network::Only(a) => b.with_only_networks(a.clone()),
        }
    };
    let dp = match security {
        Security::Off => builder().build(),
        Security::Unsecured { warning } => {
            tracing::warn!("{warning}");
            builder().build()
        }
        Security::Enclave(e) => {
            let files = rustdds::DomainParticipantSecurityConfigFiles::with_ros_default_names(&e.dir, String::new());
            match builder().builtin_security(files).build() {
                Ok(dp) => {
                    tracing::info!("DDS Security: enclave `{}` ({})", e.name, e.dir.display());
                    Ok(dp)
                }
                Err(why) => {
                    let err =
                        SecurityError::Invalid { enclave: e.name.clone(), dir: e.dir.clone(), why: format!("{why:?}") };
                    if e.strategy == Strategy::Enforce {
                        return Err(err.to_string());
                    }
                    let warning = Security::fallback_warning(&err);
                    tracing::warn!("{warning}");
                    *security = Security::Unsecured { warning };
                    builder().build()
                }
            }
        }
    };
    let dp = dp.map_err(|e| format!("cannot create the DDS participant on domain {domain}: {e:?}"))?;
    ros2_client::Context::from_domain_participant(dp).map_err(|e| format!("cannot create the ROS 2 context: {e:?}"))
}

/// Creates a node `name` in namespace `namespace`, without ros2-client's own rosout writer and
/// parameter services: `nash_ros` gives every node both (its `Rosout` and `ParameterServices`).
pub fn new_node(ctx: &ros2_client::Context, namespace: &str, name: &str) -> Result<ros2_client::Node, String> {
    let node_name =
        ros2_client::NodeName::new(namespace, name).map_err(|e| format!("node name `{namespace}/{name}`: {e:?}"))?;
    ctx.new_node(node_name, ros2_client::NodeOptions::new().enable_rosout(false).start_parameter_services(false))
        .map_err(|e| format!("cannot create node `{namespace}/{name}`: {e:?}"))
}

/// Creates a publisher on `name` with the QoS of `traffic`.
pub fn publisher<M: Serialize>(
    node: &mut ros2_client::Node,
    name: &Name,
    type_name: MessageTypeName,
    traffic: Traffic,
) -> Result<ros2_client::Publisher<M>, String> {
    let q = qos(traffic);
    let topic = node.create_topic(name, type_name, &q).map_err(|e| format!("topic {name}: {e:?}"))?;
    node.create_publisher(&topic, Some(q)).map_err(|e| format!("publisher on {name}: {e:?}"))
}

/// Creates a subscription on `name` with the QoS of `traffic`.
pub fn subscription<M: 'static>(
    node: &mut ros2_client::Node,
    name: &Name,
    type_name: MessageTypeName,
    traffic: Traffic,
) -> Result<ros2_client::Subscription<M>, String> {
    let q = qos(traffic);
    let topic = node.create_topic(name, type_name, &q).map_err(|e| format!("topic {name}: {e:?}"))?;
    node.create_subscription(&topic, Some(q)).map_err(|e| format!("subscription to {name}: {e:?}"))
}

/// Publish failures, reported once per topic. A reliable writer refuses (after blocking 100 ms)
/// when 8192 samples are unacknowledged: a subscriber that matched but does not acknowledge (a
/// stuck or half-discovered observer) stalls the topic, and the run then times out.
#[derive(Debug, Default)]
pub struct PublishErrors {
    warned: std::collections::BTreeSet<String>,
    pub count: u64,
}

impl PublishErrors {
    /// Counts a failed publish on `topic` and says so once per topic (on stderr via `tracing`
    /// of the caller: the message is returned when it is new).
    pub fn check<E: std::fmt::Debug>(&mut self, topic: &str, r: Result<(), E>) -> Option<String> {
        let e = r.err()?;
        self.count += 1;
        if self.warned.insert(topic.to_string()) {
            let mut m = format!("publishing on {topic} failed: {e:?}");
            m.truncate(300);
            m.push_str(" — a reliable subscriber on this topic may have stopped acknowledging (RustDDS blocks a writer with 8192 unacknowledged samples)");
            return Some(m);
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn domain_ids_and_networks() {
        assert_eq!(domain_id(Some(7)), Ok(7));
        assert!(domain_id(Some(300)).is_err());
        assert_eq!(Network::parse("loopback"), Ok(Network::Loopback));
        assert!(Network::parse("nope").is_err());
    }
}
