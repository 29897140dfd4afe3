//! A node's parameter services on ros2-client's service API: the six `rcl_interfaces` services
//! rclpy and `ros2 param` call (`<node>/list_parameters`, `get_parameters`, `get_parameter_types`,
//! `set_parameters`, `set_parameters_atomically`, `describe_parameters`), answered from a
//! [`ParameterTable`], and `/parameter_events` for every change. A shell: it decodes a request,
//! lets the table decide, and encodes the answer.
//!
//! Why not ros2-client's `Spinner`, which has these services: its node Spinner subscribes to
//! `/clock` as `builtin_interfaces/Time` (0.12.1, `src/node.rs` near line 714), which clashes with
//! the standard `rosgraph_msgs/Clock` our coordinator publishes, and its parameter store
//! describes every parameter as settable, without description or range. Here each node answers
//! from its own table, with descriptions, ranges and read-only flags (docs/ros2.md, "ROS arguments and parameters").

use futures::stream::{select_all, BoxStream, StreamExt};
use ros2_client::parameters::raw;
use ros2_client::rcl_interfaces as rcl;
use ros2_client::{builtin_interfaces, Name, Node, RmwRequestId, ServiceTypeName};

use crate::args::{NameKind, NodeArgs};
use crate::parameters::{Change, Declaration, ParameterTable, Range};
use crate::params::Value;

type Server<Q, A> = ros2_client::Server<Q, A>;

/// The six servers and the events publisher of one node.
pub struct ParameterServices {
    node: String,
    list: Server<rcl::ListParametersRequest, rcl::ListParametersResponse>,
    get: Server<rcl::GetParametersRequest, rcl::GetParametersResponse>,
    get_types: Server<rcl::GetParameterTypesRequest, rcl::GetParameterTypesResponse>,
    set: Server<rcl::SetParametersRequest, rcl::SetParametersResponse>,
    set_atomically: Server<rcl::SetParametersRequest, rcl::SetParametersAtomicallyResponse>,
    describe: Server<rcl::DescribeParametersRequest, rcl::DescribeParametersResponse>,
    events: ros2_client::Publisher<raw::ParameterEvent>,
}

/// A request received on one of the services.
pub enum Request {
    List(RmwRequestId, rcl::ListParametersRequest),
    Get(RmwRequestId, rcl::GetParametersRequest),
    GetTypes(RmwRequestId, rcl::GetParameterTypesRequest),
    Set(RmwRequestId, rcl::SetParametersRequest),
    SetAtomically(RmwRequestId, rcl::SetParametersRequest),
    Describe(RmwRequestId, rcl::DescribeParametersRequest),
    /// A request that could not be decoded.
    Malformed(String),
}

/// The QoS of rclcpp's services (`rmw_qos_profile_services_default`): reliable, volatile, keep last 10.
fn service_qos() -> ros2_client::QosProfile {
    use ros2_client::qos::{Durability, History, WhenFull};
    ros2_client::QosProfile::subscription_default()
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 10 })
        .reliability_reliable(WhenFull::Wait(std::time::Duration::from_millis(100)))
}

impl ParameterServices {
    /// Creates the services of `node` under its fully qualified name (remapped as the node's
    /// service rules say), and its `/parameter_events` publisher.
    pub fn create(ctx: &ros2_client::Context, node: &mut Node, args: &NodeArgs) -> Result<ParameterServices, String> {
        let fqn = args.fqn();
        let mapping = ros2_client::ServiceMapping::Enhanced;
        macro_rules! server {
            ($srv:literal) => {{
                let full = args.remap(&format!("{fqn}/{}", $srv), NameKind::Service);
                let name = Name::parse(&full).map_err(|e| format!("service name {full}: {e}"))?;
                node.create_server(
                    mapping,
                    &name,
                    &ServiceTypeName::new("rcl_interfaces", stringify_type($srv)),
                    service_qos(),
                    service_qos(),
                )
                .map_err(|e| format!("service {full}: {e:?}"))?
            }};
        }
        let list = server!("list_parameters");
        let get = server!("get_parameters");
        let get_types = server!("get_parameter_types");
        let set = server!("set_parameters");
        let set_atomically = server!("set_parameters_atomically");
        let describe = server!("describe_parameters");
        let topic = ctx.get_parameter_events_topic();
        let events =
            node.create_publisher(&topic, None).map_err(|e| format!("publisher on /parameter_events: {e:?}"))?;
        Ok(ParameterServices { node: fqn, list, get, get_types, set, set_atomically, describe, events })
    }

    /// A node's parameter services and `/rosout`, as every shell (lockstep or real time, player
    /// or coordinator) sets them up: the services of the node `args` names, its declared
    /// parameters (`table`) announced on `/parameter_events`, and its `/rosout` publisher for the
    /// logs of `player` (1-based; None: the process's).
    pub fn serve(
        ctx: &ros2_client::Context,
        node: &mut Node,
        args: &NodeArgs,
        table: &ParameterTable,
        rosout: &crate::Rosout,
        player: Option<u32>,
    ) -> Result<ParameterServices, String> {
        let services = ParameterServices::create(ctx, node, args)?;
        services.announce_declared(table);
        rosout.add_node(ctx, node, &args.fqn(), player)?;
        Ok(services)
    }

    /// [`ParameterServices::answer`], with each change logged (`who` begins the line: `"player
    /// 1: "`, or `""`) and a failed answer logged as a warning: the changes, for the node to act on.
    pub fn answer_logged(&self, table: &mut ParameterTable, req: Request, who: &str) -> Vec<Change> {
        match self.answer(table, req) {
            Ok(changes) => {
                for c in &changes {
                    tracing::info!("{who}parameter {} set to {}", c.name, c.value);
                }
                changes
            }
            Err(e) => {
                tracing::warn!("{e}");
                Vec::new()
            }
        }
    }

    /// Every request to these services, as it arrives.
    pub fn requests(&self) -> BoxStream<'_, Request> {
        fn lift<T>(r: Result<(RmwRequestId, T), ros2_client::ReadError>, f: fn(RmwRequestId, T) -> Request) -> Request {
            match r {
                Ok((id, q)) => f(id, q),
                Err(e) => Request::Malformed(format!("{e:?}")),
            }
        }
        select_all([
            self.list.receive_request_stream().map(|r| lift(r, Request::List)).boxed(),
            self.get.receive_request_stream().map(|r| lift(r, Request::Get)).boxed(),
            self.get_types.receive_request_stream().map(|r| lift(r, Request::GetTypes)).boxed(),
            self.set.receive_request_stream().map(|r| lift(r, Request::Set)).boxed(),
            self.set_atomically.receive_request_stream().map(|r| lift(r, Request::SetAtomically)).boxed(),
            self.describe.receive_request_stream().map(|r| lift(r, Request::Describe)).boxed(),
        ])
        .boxed()
    }

    /// Answers `req` from `table`; returns the changes a set made (already announced on
    /// `/parameter_events`), for the node to act on. A failed answer is returned as an error.
    pub fn answer(&self, table: &mut ParameterTable, req: Request) -> Result<Vec<Change>, String> {
        let sent = |r: Result<(), ros2_client::WriteError<()>>| {
            r.map_err(|e| format!("{}: answering a parameter request: {e:?}", self.node))
        };
        let mut changes = Vec::new();
        match req {
            Request::List(id, q) => {
                let (names, prefixes) = table.list(&q.prefixes, q.depth);
                sent(self.list.send_response(
                    id,
                    rcl::ListParametersResponse { result: rcl::ListParametersResult { names, prefixes } },
                ))?;
            }
            Request::Get(id, q) => {
                let values = q.names.iter().map(|n| raw_value(table.get(n))).collect();
                sent(self.get.send_response(id, rcl::GetParametersResponse { values }))?;
            }
            Request::GetTypes(id, q) => {
                let values = q.names.iter().map(|n| raw_value(table.get(n)).ptype).collect();
                sent(self.get_types.send_response(id, rcl::GetParameterTypesResponse { values }))?;
            }
            Request::Describe(id, q) => {
                let values = q.names.iter().map(|n| descriptor(n, table.describe(n))).collect();
                sent(self.describe.send_response(id, rcl::DescribeParametersResponse { values }))?;
            }
            Request::Set(id, q) => {
                let mut results = Vec::new();
                for p in q.parameter {
                    match from_raw(&p.value).and_then(|v| table.set(&p.name, v)) {
                        Ok(c) => {
                            changes.push(c);
                            results.push(raw::SetParametersResult { successful: true, reason: String::new() });
                        }
                        Err(reason) => results.push(raw::SetParametersResult { successful: false, reason }),
                    }
                }
                sent(self.set.send_response(id, rcl::SetParametersResponse { results }))?;
            }
            Request::SetAtomically(id, q) => {
                let values: Result<Vec<(String, Option<Value>)>, String> =
                    q.parameter.iter().map(|p| from_raw(&p.value).map(|v| (p.name.clone(), v))).collect();
                let result = match values.and_then(|v| table.set_atomically(v)) {
                    Ok(c) => {
                        changes = c;
                        raw::SetParametersResult { successful: true, reason: String::new() }
                    }
                    Err(reason) => raw::SetParametersResult { successful: false, reason },
                };
                sent(self.set_atomically.send_response(id, rcl::SetParametersAtomicallyResponse { result }))?;
            }
            Request::Malformed(e) => return Err(format!("{}: a malformed parameter request: {e}", self.node)),
        }
        if !changes.is_empty() {
            self.announce(Vec::new(), &changes);
        }
        Ok(changes)
    }

    /// Announces the declared parameters on `/parameter_events` (rclcpp does so when a node
    /// declares them).
    pub fn announce_declared(&self, table: &ParameterTable) {
        let all: Vec<Change> = table
            .names()
            .map(|n| Change { name: n.to_string(), value: table.get(n).expect("listed").clone() })
            .collect();
        self.announce(all, &[]);
    }

    fn announce(&self, new: Vec<Change>, changed: &[Change]) {
        let p = |c: &Change| raw::Parameter { name: c.name.clone(), value: raw_value(Some(&c.value)) };
        let ev = raw::ParameterEvent {
            stamp: builtin_interfaces::Time::now(),
            node: self.node.clone(),
            new_parameters: new.iter().map(p).collect(),
            changed_parameters: changed.iter().map(p).collect(),
            deleted_parameters: Vec::new(),
        };
        if let Err(e) = self.events.publish(ev) {
            tracing::warn!("{}: publishing on /parameter_events failed: {e:?}", self.node);
        }
    }
}

fn stringify_type(service: &str) -> &'static str {
    match service {
        "list_parameters" => "ListParameters",
        "get_parameters" => "GetParameters",
        "get_parameter_types" => "GetParameterTypes",
        "set_parameters" => "SetParameters",
        "set_parameters_atomically" => "SetParametersAtomically",
        _ => "DescribeParameters",
    }
}

fn raw_value(v: Option<&Value>) -> raw::ParameterValue {
    let mut r = raw::ParameterValue {
        ptype: raw::ParameterType::NOT_SET,
        boolean_value: false,
        int_value: 0,
        double_value: 0.0,
        string_value: String::new(),
        byte_array: Vec::new(),
        bool_array: Vec::new(),
        int_array: Vec::new(),
        double_array: Vec::new(),
        string_array: Vec::new(),
    };
    match v {
        None => {}
        Some(Value::Bool(b)) => (r.ptype, r.boolean_value) = (raw::ParameterType::BOOL, *b),
        Some(Value::Integer(i)) => (r.ptype, r.int_value) = (raw::ParameterType::INTEGER, *i),
        Some(Value::Double(d)) => (r.ptype, r.double_value) = (raw::ParameterType::DOUBLE, *d),
        Some(Value::String(s)) => (r.ptype, r.string_value) = (raw::ParameterType::STRING, s.clone()),
        Some(Value::BoolArray(a)) => (r.ptype, r.bool_array) = (raw::ParameterType::BOOL_ARRAY, a.clone()),
        Some(Value::IntegerArray(a)) => (r.ptype, r.int_array) = (raw::ParameterType::INTEGER_ARRAY, a.clone()),
        Some(Value::DoubleArray(a)) => (r.ptype, r.double_array) = (raw::ParameterType::DOUBLE_ARRAY, a.clone()),
        Some(Value::StringArray(a)) => (r.ptype, r.string_array) = (raw::ParameterType::STRING_ARRAY, a.clone()),
    }
    r
}

/// A requested value; `None` is NOT_SET (an undeclare, which our nodes refuse).
fn from_raw(r: &raw::ParameterValue) -> Result<Option<Value>, String> {
    Ok(Some(match r.ptype {
        raw::ParameterType::NOT_SET => return Ok(None),
        raw::ParameterType::BOOL => Value::Bool(r.boolean_value),
        raw::ParameterType::INTEGER => Value::Integer(r.int_value),
        raw::ParameterType::DOUBLE => Value::Double(r.double_value),
        raw::ParameterType::STRING => Value::String(r.string_value.clone()),
        raw::ParameterType::BOOL_ARRAY => Value::BoolArray(r.bool_array.clone()),
        raw::ParameterType::INTEGER_ARRAY => Value::IntegerArray(r.int_array.clone()),
        raw::ParameterType::DOUBLE_ARRAY => Value::DoubleArray(r.double_array.clone()),
        raw::ParameterType::STRING_ARRAY => Value::StringArray(r.string_array.clone()),
        t => return Err(format!("parameter type {t} is not one our nodes use")),
    }))
}

fn descriptor(name: &str, d: Option<&Declaration>) -> raw::ParameterDescriptor {
    let Some(d) = d else {
        return raw::ParameterDescriptor {
            name: name.to_string(),
            r#type: raw::ParameterType::NOT_SET,
            description: String::new(),
            additional_constraints: String::new(),
            read_only: false,
            dynamic_typing: false,
            floating_point_range: Vec::new(),
            integer_range: Vec::new(),
        };
    };
    let (floating_point_range, integer_range) = match d.range {
        Some(Range::Double { from, to }) => {
            (vec![raw::FloatingPointRange { from_value: from, to_value: to, step: 0.0 }], Vec::new())
        }
        Some(Range::Integer { from, to }) => {
            (Vec::new(), vec![raw::IntegerRange { from_value: from, to_value: to, step: 0 }])
        }
        None => (Vec::new(), Vec::new()),
    };
    raw::ParameterDescriptor {
        name: d.name.clone(),
        r#type: raw_value(Some(&d.value)).ptype,
        description: d.description.clone(),
        additional_constraints: d.constraints.clone(),
        read_only: d.read_only,
        dynamic_typing: false,
        floating_point_range,
        integer_range,
    }
}
