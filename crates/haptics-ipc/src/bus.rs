//! The host's iceoryx2 topics: every stage of the Omni and MagPen loops, published in shared
//! memory for other processes, and the two inputs other processes send the host.
//!
//! ```no_run
//! # fn main() -> Result<(), haptics_ipc::IpcError> {
//! use haptics_ipc::{Bus, OmniPoseSample, OmniTopics, monotonic_ns};
//! let bus = Bus::new("haptics")?;              // one iceoryx2 node per process
//! let mut omni = OmniTopics::open(&bus)?;      // haptics/omni/{frame,pose,command,status,intent}
//! // once per frame, in the loop:
//! let pose = OmniPoseSample { t_ns: monotonic_ns(), ..OmniPoseSample::ZERO };
//! omni.publish_pose(&pose)?;                   // bounded in time
//! let force = omni.latest_intent(monotonic_ns())?.map_or([0.0; 3], |i| i.force);
//! # let _ = force; Ok(()) }
//! ```
//!
//! # Quality of service (see [`Qos`] and the host README)
//! * **Streams** (`omni/frame`, `omni/command`, `magpen/pen`, `magpen/command`): the service
//!   never overwrites (`enable_safe_overflow(false)`); each subscriber buffers about one second
//!   of samples (1024 at 1 kHz). When a subscriber's buffer is full, the publisher retries for at most
//!   [`BusOptions::retry_budget`] (default 0: no wait at all) and then drops the sample *for that
//!   subscriber*, counting it in [`PublisherCounters::dropped`]. A publish therefore never
//!   blocks the loop for longer than the budget per stalled subscriber — never
//!   `RetryUntilDelivered`, which would hand the loop's deadline to another process.
//! * **States** (`omni/pose`, `omni/status`, `magpen/plan`, `magpen/status`) and **inputs**
//!   (`omni/intent`, `magpen/reference`): safe overflow, the newest sample wins. A slow
//!   subscriber loses the oldest samples; iceoryx2 does not tell the publisher, so every
//!   [`Subscriber`] counts the gaps in `seq` ([`SubscriberCounters::missed`]).
//!
//! Nothing is dropped silently: the publisher's counters reach `OmniStatusSample::ipc_dropped`
//! ([`OmniTopics::publish_status`] fills it in) and every subscriber knows what it missed.
//!
//! # One host per root
//! Every topic the host publishes admits one publisher ([`HOST_PUBLISHERS`]). A second host
//! on the same root cannot create its publishers: [`Bus::publisher`] (and so
//! [`OmniTopics::open`], [`MagPenTopics::open`]) fails with [`IpcError::AlreadyPublished`],
//! naming the root, the topic and the process in the way (pid, node name — see
//! [`Bus::with_name`] — and executable). The two inputs admit [`INPUT_PUBLISHERS`] senders.
//! A process killed with `SIGKILL` leaves its ports registered; they are removed before they
//! can refuse anyone (node creation cleans dead nodes up, and a refused publisher cleans up
//! and tries once more).
//!
//! Ports use `ipc_threadsafe::Service`: the topic sets are `Send`, so a loop may be moved to
//! its own thread (the cost is one uncontended mutex per operation). The node does not install
//! signal handlers (the host's Ctrl-C handler stays in charge).

use std::fmt;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use iceoryx2::identifiers::{UniqueNodeId, UniquePublisherId};
use iceoryx2::node::{NodeCreationFailure, NodeView};
use iceoryx2::port::publisher::{Publisher as IoxPublisher, PublisherCreateError};
use iceoryx2::port::subscriber::{Subscriber as IoxSubscriber, SubscriberCreateError};
use iceoryx2::port::{BackpressureAction, BackpressureInfo, LoanError, ReceiveError, SendError};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use iceoryx2::service::service_name::ServiceNameError;

use crate::payloads::*;

/// The iceoryx2 service type of every port here (shared memory between processes; ports are
/// `Send`).
pub type Svc = ipc_threadsafe::Service;

/// The monotonic clock every `t_ns` uses: ns of the system-wide `CLOCK_MONOTONIC`, comparable
/// between processes on one machine. 0 if the clock cannot be read (it always can on Linux).
pub fn monotonic_ns() -> u64 {
    match nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC) {
        Ok(t) => (t.tv_sec() as u64)
            .saturating_mul(1_000_000_000)
            .saturating_add(t.tv_nsec() as u64),
        Err(_) => 0,
    }
}

/// Everything that can go wrong on the bus. Creation errors name the service; hot-path errors
/// name the topic without allocating.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// The root is not usable in a service name.
    #[error("IPC root {root:?}: {reason}")]
    BadRoot {
        /// The root given.
        root: String,
        /// Why.
        reason: &'static str,
    },
    /// iceoryx2 rejected a service name.
    #[error("service name {name:?}: {error}")]
    ServiceName {
        /// The full name.
        name: String,
        /// iceoryx2's reason.
        error: ServiceNameError,
    },
    /// iceoryx2 rejected the node's name (longer than 128 bytes).
    #[error("node name {name:?}: {error}")]
    NodeName {
        /// The name asked for.
        name: String,
        /// iceoryx2's reason.
        error: SemanticStringError,
    },
    /// The node could not be created (shared memory, permissions).
    #[error("cannot create the iceoryx2 node: {0}")]
    Node(NodeCreationFailure),
    /// The service could not be opened or created — typically another participant opened it
    /// with another payload type or QoS.
    #[error(
        "cannot open service {name:?}: {error} (another participant may use another payload type or QoS)"
    )]
    Service {
        /// The full service name.
        name: String,
        /// iceoryx2's reason.
        error: PublishSubscribeOpenOrCreateError,
    },
    /// A host topic already has its one publisher ([`HOST_PUBLISHERS`]) in a live process:
    /// another host publishes on this root. Its samples and ours would interleave, each with
    /// its own `seq`, so no subscriber could tell; the second host is refused instead.
    #[error(
        "IPC root {root:?}: {topic} already has its publisher{}: one host per root",
        other.as_ref().map_or_else(String::new, |o| format!(" ({o})"))
    )]
    AlreadyPublished {
        /// The root.
        root: String,
        /// The topic below the root.
        topic: &'static str,
        /// The process that publishes it, as far as iceoryx2 can tell (boxed: keeps the
        /// error small on the hot path's `Result`s).
        other: Option<Box<OtherPublisher>>,
    },
    /// A publisher port could not be created (e.g. an input's publisher limit).
    #[error("cannot create a publisher on {name:?}: {error}")]
    Publisher {
        /// The full service name.
        name: String,
        /// iceoryx2's reason.
        error: PublisherCreateError,
    },
    /// A subscriber port could not be created (e.g. the service's subscriber limit).
    #[error("cannot create a subscriber on {name:?}: {error}")]
    Subscriber {
        /// The full service name.
        name: String,
        /// iceoryx2's reason.
        error: SubscriberCreateError,
    },
    /// No sample could be loaned (counted in [`PublisherCounters::failed`]).
    #[error("{topic}: no sample to loan: {error}")]
    Loan {
        /// The topic below the root.
        topic: &'static str,
        /// iceoryx2's reason.
        error: LoanError,
    },
    /// A loaned sample could not be sent (counted in [`PublisherCounters::failed`]).
    #[error("{topic}: send failed: {error}")]
    Send {
        /// The topic below the root.
        topic: &'static str,
        /// iceoryx2's reason.
        error: SendError,
    },
    /// Receiving failed.
    #[error("{topic}: receive failed: {error}")]
    Receive {
        /// The topic below the root.
        topic: &'static str,
        /// iceoryx2's reason.
        error: ReceiveError,
    },
}

/// The process behind a publisher that is in the way ([`IpcError::AlreadyPublished`]): what
/// iceoryx2's node registry says about its node.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct OtherPublisher {
    /// Its process id.
    pub pid: Option<i32>,
    /// Its node's name (`haptics omni`, see [`BusOptions::node_name`]); `None` if unnamed.
    pub node: Option<String>,
    /// The file name of its executable, if iceoryx2 could read it.
    pub executable: Option<String>,
    /// iceoryx2 sees the process dead but could not remove its node (another user's, or
    /// being cleaned up by another process right now).
    pub dead: bool,
}

impl fmt::Display for OtherPublisher {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut parts = Vec::new();
        if let Some(pid) = self.pid {
            parts.push(format!("pid {pid}"));
        }
        if let Some(node) = &self.node {
            parts.push(format!("node {node:?}"));
        }
        if let Some(exe) = &self.executable {
            parts.push(format!("executable {exe}"));
        }
        if self.dead {
            parts.push("dead, not cleaned up yet".into());
        }
        if parts.is_empty() {
            f.write_str("another process")
        } else {
            f.write_str(&parts.join(", "))
        }
    }
}

/// How a [`Bus`] is set up.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BusOptions {
    /// The first part of every service name: `ROOT/omni/pose`. Default `haptics`; tests use a
    /// unique one (`test-<pid>-<n>/haptics`) so that parallel runs never meet.
    pub root: String,
    /// The iceoryx2 node's name (e.g. `haptics omni`), which other processes see in the node
    /// registry and a refused second host names ([`IpcError::AlreadyPublished`]). Default
    /// `None`: unnamed.
    pub node_name: Option<String>,
    /// How long a publish on a stream topic may wait for a subscriber with a full buffer before
    /// it drops the sample for that subscriber (and counts it). Default zero: the loop never
    /// waits; the 1 s buffer is the slack. A non-zero budget is spent per stalled subscriber
    /// and per sample, yielding the CPU meanwhile, so keep it in microseconds.
    pub retry_budget: Duration,
}

impl Default for BusOptions {
    fn default() -> Self {
        Self {
            root: DEFAULT_ROOT.to_string(),
            node_name: None,
            retry_budget: Duration::ZERO,
        }
    }
}

/// One iceoryx2 node of this process and the topic root. Create it once; open topic sets,
/// publishers and subscribers from it.
pub struct Bus {
    node: Node<Svc>,
    options: BusOptions,
}

impl fmt::Debug for Bus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Bus")
            .field("options", &self.options)
            .finish()
    }
}

impl Bus {
    /// A bus under `root` with the default options.
    pub fn new(root: &str) -> Result<Self, IpcError> {
        Self::with_options(BusOptions {
            root: root.to_string(),
            ..BusOptions::default()
        })
    }

    /// A bus under `root` whose node is called `name` (`haptics omni`): what a refused second
    /// host reads about this one.
    pub fn with_name(root: &str, name: &str) -> Result<Self, IpcError> {
        Self::with_options(BusOptions {
            root: root.to_string(),
            node_name: Some(name.to_string()),
            ..BusOptions::default()
        })
    }

    /// A bus with explicit options. Creating the node removes what dead processes left
    /// behind (iceoryx2's default), so a host killed with `SIGKILL` does not keep the next one
    /// on its root out.
    pub fn with_options(options: BusOptions) -> Result<Self, IpcError> {
        check_root(&options.root)?;
        // Without this call iceoryx2 ignores IOX2_LOG_LEVEL and prints a warning per node
        // ("no config file was loaded"); errors still show.
        set_log_level_from_env_or(LogLevel::Error);
        let mut builder = NodeBuilder::new()
            // The host installs its own Ctrl-C handler; iceoryx2 must not replace it.
            .signal_handling_mode(SignalHandlingMode::Disabled);
        if let Some(name) = &options.node_name {
            let node_name = NodeName::new(name).map_err(|error| IpcError::NodeName {
                name: name.clone(),
                error,
            })?;
            builder = builder.name(&node_name);
        }
        let node = builder.create::<Svc>().map_err(IpcError::Node)?;
        Ok(Self { node, options })
    }

    /// The topic root.
    pub fn root(&self) -> &str {
        &self.options.root
    }

    /// The options the bus was created with.
    pub fn options(&self) -> &BusOptions {
        &self.options
    }

    /// The full service name of `topic` (below the root): `ROOT/topic`.
    pub fn service_name(&self, topic: &str) -> String {
        format!("{}/{topic}", self.options.root)
    }

    /// Removes what dead processes left behind (their nodes, and their ports from every
    /// service) and returns how many nodes were cleaned up. Until then a killed subscriber
    /// of a stream topic still counts as connected, and every sample is counted as dropped for
    /// it. Cheap but not free (it scans the node directory): call it at the status period,
    /// not every tick. Never waits for a lock another process holds.
    pub fn cleanup_dead_nodes(&self) -> u64 {
        self.node.try_cleanup_dead_nodes().cleanups
    }

    /// The iceoryx2 node, for what this module does not wrap (events, waitsets).
    pub fn node(&self) -> &Node<Svc> {
        &self.node
    }

    fn open_service<T: IpcPayload + ZeroCopySend + fmt::Debug>(
        &self,
    ) -> Result<(String, PubSubFactory<Svc, T, ()>), IpcError> {
        let name = self.service_name(T::TOPIC);
        let service_name = ServiceName::new(&name).map_err(|error| IpcError::ServiceName {
            name: name.clone(),
            error,
        })?;
        let q = T::QOS;
        let service = self
            .node
            .service_builder(&service_name)
            .publish_subscribe::<T>()
            .enable_safe_overflow(q.safe_overflow)
            .subscriber_max_buffer_size(q.buffer)
            .history_size(q.history)
            .max_publishers(q.max_publishers)
            .max_subscribers(q.max_subscribers)
            .open_or_create()
            .map_err(|error| IpcError::Service {
                name: name.clone(),
                error,
            })?;
        Ok((name, service))
    }

    /// A publisher on `T`'s topic, with `T::QOS`.
    ///
    /// A host topic ([`Direction::FromHost`]) has one publisher per root: while another live
    /// process (or this one) has it, this fails with [`IpcError::AlreadyPublished`], naming
    /// that process. A publisher left behind by a dead process is removed first (its node
    /// cleaned up) and does not count.
    pub fn publisher<T: IpcPayload + ZeroCopySend + fmt::Debug>(
        &self,
    ) -> Result<Publisher<T>, IpcError> {
        let (name, service) = self.open_service::<T>()?;
        let dropped = Arc::new(AtomicU64::new(0));
        let port = match self.create_port(&service, &dropped) {
            Err(PublisherCreateError::ExceedsMaxSupportedPublishers) => {
                // Perhaps a killed process's port, until its node is cleaned up (node
                // creation does that, but without waiting for a cleaner in another process).
                self.cleanup_dead_nodes_waiting();
                self.create_port(&service, &dropped)
            }
            other => other,
        };
        let port = match port {
            Ok(port) => port,
            Err(PublisherCreateError::ExceedsMaxSupportedPublishers)
                if T::DIRECTION == Direction::FromHost =>
            {
                return Err(self.already_published::<T>(&service, None));
            }
            Err(error) => return Err(IpcError::Publisher { name, error }),
        };
        // The limit is the creator's: a service created by a participant that admits more
        // publishers (an older build, a mirror with other settings) still gets one host.
        if T::DIRECTION == Direction::FromHost
            && service.dynamic_config().number_of_publishers() > HOST_PUBLISHERS
        {
            self.cleanup_dead_nodes_waiting();
            if service.dynamic_config().number_of_publishers() > HOST_PUBLISHERS {
                return Err(self.already_published::<T>(&service, Some(port.id())));
            }
        }
        let spare = port.loan_uninit().ok();
        Ok(Publisher {
            spare,
            service,
            port,
            name,
            next_seq: 0,
            published: 0,
            failed: 0,
            dropped,
        })
    }

    /// A publisher port on `service` whose backpressure handler counts into `dropped`.
    fn create_port<T: IpcPayload + ZeroCopySend + fmt::Debug>(
        &self,
        service: &PubSubFactory<Svc, T, ()>,
        dropped: &Arc<AtomicU64>,
    ) -> Result<IoxPublisher<Svc, T, ()>, PublisherCreateError> {
        let counter = Arc::clone(dropped);
        let budget = self.options.retry_budget;
        // Called by iceoryx2 only on a non-overflowing service whose subscriber buffer is
        // full: retry within the budget, then drop for that subscriber and count it.
        let handler = move |info: &BackpressureInfo| {
            if info.elapsed_time < budget {
                BackpressureAction::Retry
            } else {
                counter.fetch_add(1, Ordering::Relaxed);
                BackpressureAction::DiscardData
            }
        };
        service
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .set_backpressure_handler(handler)
            .create()
    }

    /// Removes dead processes' nodes, waiting up to 100 ms for each one that another process
    /// is cleaning up right now. For start-up only (it may wait), never the loop.
    fn cleanup_dead_nodes_waiting(&self) {
        self.node
            .blocking_cleanup_dead_nodes(Duration::from_millis(100));
    }

    /// The error for a host topic whose publisher is taken: names the process of the first
    /// publisher on `service` other than `except` (our own port, if it was created).
    fn already_published<T: IpcPayload + ZeroCopySend + fmt::Debug>(
        &self,
        service: &PubSubFactory<Svc, T, ()>,
        except: Option<UniquePublisherId>,
    ) -> IpcError {
        let mut node = None;
        service.dynamic_config().list_publishers(|p| {
            if Some(p.publisher_id) == except {
                CallbackProgression::Continue
            } else {
                node = Some(p.node_id);
                CallbackProgression::Stop
            }
        });
        IpcError::AlreadyPublished {
            root: self.options.root.clone(),
            topic: T::TOPIC,
            other: node.map(|id| Box::new(self.describe_node(id))),
        }
    }

    /// What the node registry says about node `id`.
    fn describe_node(&self, id: UniqueNodeId) -> OtherPublisher {
        let state = Node::<Svc>::state_of(self.node.config(), id).ok().flatten();
        let (details, dead) = match &state {
            Some(NodeState::Alive(view)) => (view.details().clone(), false),
            Some(NodeState::Dead(view)) => (view.details().clone(), true),
            _ => (None, false),
        };
        let pid = details
            .as_ref()
            .map(|d| d.process_id().value())
            .or_else(|| id.pid::<Svc>().ok().map(|p| p.value()));
        OtherPublisher {
            pid,
            node: details
                .as_ref()
                .map(|d| d.name().to_string())
                .filter(|n| !n.is_empty()),
            executable: details.as_ref().map(|d| d.executable().to_string()),
            dead,
        }
    }

    /// A subscriber on `T`'s topic, with `T::QOS` (and the service's history).
    pub fn subscriber<T: IpcPayload + ZeroCopySend + fmt::Debug>(
        &self,
    ) -> Result<Subscriber<T>, IpcError> {
        self.subscriber_with_history::<T>(T::QOS.history)
    }

    /// A subscriber that asks for `history` past samples on connecting (at most the QoS's).
    pub fn subscriber_with_history<T: IpcPayload + ZeroCopySend + fmt::Debug>(
        &self,
        history: usize,
    ) -> Result<Subscriber<T>, IpcError> {
        let (name, service) = self.open_service::<T>()?;
        let port = service
            .subscriber_builder()
            .history_request(history.min(T::QOS.history))
            .create()
            .map_err(|error| IpcError::Subscriber {
                name: name.clone(),
                error,
            })?;
        Ok(Subscriber {
            service,
            port,
            name,
            gaps: GapCounter::default(),
            received: 0,
            rejected: 0,
        })
    }
}

fn check_root(root: &str) -> Result<(), IpcError> {
    let bad = |reason| {
        Err(IpcError::BadRoot {
            root: root.to_string(),
            reason,
        })
    };
    if root.is_empty() {
        return bad("empty");
    }
    if root.starts_with('/') || root.ends_with('/') {
        return bad("must not start or end with '/'");
    }
    if root.split('/').any(str::is_empty) {
        return bad("empty path segment");
    }
    if root.chars().any(|c| c.is_control() || c.is_whitespace()) {
        return bad("whitespace or control characters");
    }
    Ok(())
}

/// What a [`Publisher`] did since it was created.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct PublisherCounters {
    /// Samples handed to iceoryx2 successfully.
    pub published: u64,
    /// (sample, subscriber) deliveries dropped because that subscriber's buffer stayed full
    /// (stream topics only; on state topics iceoryx2 overwrites and subscribers count).
    pub dropped: u64,
    /// Publishes that failed (no sample to loan, send error); their `seq` is skipped, so
    /// subscribers see the gap too.
    pub failed: u64,
}

impl PublisherCounters {
    /// Samples some subscriber did not get because of this publisher: `dropped + failed`.
    pub fn lost(&self) -> u64 {
        self.dropped.saturating_add(self.failed)
    }
}

/// A typed publisher that stamps `seq` and counts what it could not deliver.
pub struct Publisher<T: IpcPayload + ZeroCopySend + fmt::Debug> {
    /// The next sample, loaned after each send so that a publish is only write + send (the
    /// loan is off the latency path). Declared first: dropped before the port.
    spare: Option<iceoryx2::sample_mut_uninit::SampleMutUninit<Svc, core::mem::MaybeUninit<T>, ()>>,
    service: PubSubFactory<Svc, T, ()>,
    port: IoxPublisher<Svc, T, ()>,
    name: String,
    next_seq: u64,
    published: u64,
    failed: u64,
    dropped: Arc<AtomicU64>,
}

impl<T: IpcPayload + ZeroCopySend + fmt::Debug> fmt::Debug for Publisher<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Publisher")
            .field("name", &self.name)
            .field("counters", &self.counters())
            .finish()
    }
}

impl<T: IpcPayload + ZeroCopySend + fmt::Debug> Publisher<T> {
    /// Publishes a copy of `sample` with the next `seq` (the caller's `seq` is ignored) and
    /// returns that `seq`. Bounded in time (see [`BusOptions::retry_budget`]). Allocates
    /// nothing itself; iceoryx2 0.10 boxes one ~100-byte state per loaned sample (freed on
    /// send), the only heap use on the path (`tests/ipc.rs` counts it). On error the sample is
    /// lost, counted, and its `seq` skipped.
    pub fn publish(&mut self, sample: &T) -> Result<u64, IpcError> {
        let seq = self.next_seq;
        self.next_seq = self.next_seq.wrapping_add(1);
        let loaned = match self
            .spare
            .take()
            .map_or_else(|| self.port.loan_uninit(), Ok)
        {
            Ok(s) => s,
            Err(error) => {
                self.failed += 1;
                return Err(IpcError::Loan {
                    topic: T::TOPIC,
                    error,
                });
            }
        };
        let mut sample = loaned.write_payload(*sample);
        sample.payload_mut().set_seq(seq);
        let sent = sample.send();
        self.spare = self.port.loan_uninit().ok();
        match sent {
            Ok(_) => {
                self.published += 1;
                Ok(seq)
            }
            Err(error) => {
                self.failed += 1;
                Err(IpcError::Send {
                    topic: T::TOPIC,
                    error,
                })
            }
        }
    }

    /// The counters so far.
    pub fn counters(&self) -> PublisherCounters {
        PublisherCounters {
            published: self.published,
            dropped: self.dropped.load(Ordering::Relaxed),
            failed: self.failed,
        }
    }

    /// Subscribers currently connected to the service (any process).
    pub fn subscriber_count(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    /// The full service name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The `seq` the next publish will carry.
    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }
}

/// What a [`Subscriber`] saw since it was created.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct SubscriberCounters {
    /// Samples received.
    pub received: u64,
    /// Samples that never arrived: the gaps in each publisher's `seq` (overwritten in a full
    /// buffer, dropped by the publisher, or failed publishes).
    pub missed: u64,
    /// Received samples that failed validation (inputs only).
    pub rejected: u64,
}

/// Counts gaps in `seq` per publisher (a topic may have several; at most 4 are tracked at
/// once, the oldest entry is replaced).
#[derive(Debug, Default)]
struct GapCounter {
    last: [Option<(UniquePublisherId, u64)>; 4],
    next_slot: usize,
    missed: u64,
}

impl GapCounter {
    fn see(&mut self, publisher: UniquePublisherId, seq: u64) {
        for (id, last) in self.last.iter_mut().flatten() {
            if *id == publisher {
                // A seq at or below the last one is a restarted sender: start counting anew.
                if seq > *last {
                    self.missed = self.missed.saturating_add(seq - *last - 1);
                }
                *last = seq;
                return;
            }
        }
        // First sample of this publisher: nothing to compare with.
        if let Some(slot) = self.last.get_mut(self.next_slot) {
            *slot = Some((publisher, seq));
        }
        self.next_slot = (self.next_slot + 1) % 4;
    }
}

/// A typed subscriber that counts gaps.
pub struct Subscriber<T: IpcPayload + ZeroCopySend + fmt::Debug> {
    service: PubSubFactory<Svc, T, ()>,
    port: IoxSubscriber<Svc, T, ()>,
    name: String,
    gaps: GapCounter,
    received: u64,
    rejected: u64,
}

impl<T: IpcPayload + ZeroCopySend + fmt::Debug> fmt::Debug for Subscriber<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Subscriber")
            .field("name", &self.name)
            .field("counters", &self.counters())
            .finish()
    }
}

impl<T: IpcPayload + ZeroCopySend + fmt::Debug> Subscriber<T> {
    /// The next sample, copied out of shared memory, or `None` if there is none now. Never
    /// waits.
    pub fn receive(&mut self) -> Result<Option<T>, IpcError> {
        let mut out = None;
        self.receive_with(|s| out = Some(*s))?;
        Ok(out)
    }

    /// Hands the next sample to `f` in place (no copy; for the 32 kB reference) and returns
    /// whether there was one.
    pub fn receive_with(&mut self, f: impl FnOnce(&T)) -> Result<bool, IpcError> {
        match self.port.receive() {
            Ok(Some(sample)) => {
                self.received += 1;
                self.gaps
                    .see(sample.header().publisher_id(), sample.payload().seq());
                f(sample.payload());
                Ok(true)
            }
            Ok(None) => Ok(false),
            Err(error) => Err(IpcError::Receive {
                topic: T::TOPIC,
                error,
            }),
        }
    }

    /// Drains the buffer and returns the newest sample, if any arrived.
    pub fn latest(&mut self) -> Result<Option<T>, IpcError> {
        let mut newest = None;
        while let Some(s) = self.receive()? {
            newest = Some(s);
        }
        Ok(newest)
    }

    /// The counters so far.
    pub fn counters(&self) -> SubscriberCounters {
        SubscriberCounters {
            received: self.received,
            missed: self.gaps.missed,
            rejected: self.rejected,
        }
    }

    /// Publishers currently connected to the service (any process).
    pub fn publisher_count(&self) -> usize {
        self.service.dynamic_config().number_of_publishers()
    }

    /// The full service name.
    pub fn name(&self) -> &str {
        &self.name
    }
}

/// The counters of every Omni topic.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct OmniCounters {
    /// `omni/frame`.
    pub frame: PublisherCounters,
    /// `omni/pose`.
    pub pose: PublisherCounters,
    /// `omni/command`.
    pub command: PublisherCounters,
    /// `omni/status`.
    pub status: PublisherCounters,
    /// `omni/intent` (input).
    pub intent: SubscriberCounters,
}

/// The Omni loop's topics: four it publishes, the intent it reads.
#[derive(Debug)]
pub struct OmniTopics {
    frame: Publisher<OmniFrameSample>,
    pose: Publisher<OmniPoseSample>,
    command: Publisher<OmniCommandSample>,
    status: Publisher<OmniStatusSample>,
    intent: Subscriber<OmniIntentSample>,
    /// The newest valid intent and the host time it arrived (ns).
    active: Option<(OmniIntentSample, u64)>,
    last_rejected: Option<InvalidIntent>,
}

impl OmniTopics {
    /// Opens (or creates) `ROOT/omni/*`.
    pub fn open(bus: &Bus) -> Result<Self, IpcError> {
        Ok(Self {
            frame: bus.publisher()?,
            pose: bus.publisher()?,
            command: bus.publisher()?,
            status: bus.publisher()?,
            // No history: an intent sent before this host started must not act.
            intent: bus.subscriber_with_history(0)?,
            active: None,
            last_rejected: None,
        })
    }

    /// Publishes a sensor frame; returns its `seq`.
    pub fn publish_frame(&mut self, s: &OmniFrameSample) -> Result<u64, IpcError> {
        self.frame.publish(s)
    }

    /// Publishes a pose; returns its `seq`.
    pub fn publish_pose(&mut self, s: &OmniPoseSample) -> Result<u64, IpcError> {
        self.pose.publish(s)
    }

    /// Publishes a coil command; returns its `seq`.
    pub fn publish_command(&mut self, s: &OmniCommandSample) -> Result<u64, IpcError> {
        self.command.publish(s)
    }

    /// Publishes a status with `ipc_dropped` set to [`Self::ipc_dropped`] (the caller's value
    /// is replaced); returns its `seq`.
    pub fn publish_status(&mut self, s: &OmniStatusSample) -> Result<u64, IpcError> {
        let mut s = *s;
        s.ipc_dropped = self.ipc_dropped();
        self.status.publish(&s)
    }

    /// Reads every intent that arrived and returns the one in effect at `now_ns` (host
    /// `CLOCK_MONOTONIC`, e.g. [`monotonic_ns`]): the newest valid intent, unless it is older
    /// than its timeout — then `None`, i.e. zero force. Invalid samples (a NaN force) are
    /// skipped, counted in [`SubscriberCounters::rejected`] and kept in
    /// [`Self::last_rejected_intent`]; they never replace a valid intent. Never waits.
    pub fn latest_intent(&mut self, now_ns: u64) -> Result<Option<OmniIntentSample>, IpcError> {
        while let Some(s) = self.intent.receive()? {
            match s.validate() {
                Ok(()) => self.active = Some((s, now_ns)),
                Err(e) => {
                    self.intent.rejected += 1;
                    self.last_rejected = Some(e);
                }
            }
        }
        if let Some((s, at)) = self.active {
            if now_ns.saturating_sub(at) <= s.timeout_ns() {
                return Ok(Some(s));
            }
            self.active = None;
        }
        Ok(None)
    }

    /// Why the last rejected intent was rejected.
    pub fn last_rejected_intent(&self) -> Option<InvalidIntent> {
        self.last_rejected
    }

    /// Every counter.
    pub fn counters(&self) -> OmniCounters {
        OmniCounters {
            frame: self.frame.counters(),
            pose: self.pose.counters(),
            command: self.command.counters(),
            status: self.status.counters(),
            intent: self.intent.counters(),
        }
    }

    /// Samples the host could not deliver on its four topics (dropped + failed).
    pub fn ipc_dropped(&self) -> u64 {
        let c = self.counters();
        [c.frame, c.pose, c.command, c.status]
            .iter()
            .map(PublisherCounters::lost)
            .fold(0, u64::saturating_add)
    }
}

/// A reference path received on `magpen/reference`, validated.
#[derive(Clone, Debug, PartialEq)]
pub struct Reference {
    /// The sender's `seq`.
    pub seq: u64,
    /// Vertices, MagPen frame (m), at least two, all finite.
    pub points: Vec<[f64; 2]>,
    /// Whether the path closes.
    pub closed: bool,
}

/// The counters of every MagPen topic.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct MagPenCounters {
    /// `magpen/pen`.
    pub pen: PublisherCounters,
    /// `magpen/plan`.
    pub plan: PublisherCounters,
    /// `magpen/command`.
    pub command: PublisherCounters,
    /// `magpen/status`.
    pub status: PublisherCounters,
    /// `magpen/reference` (input).
    pub reference: SubscriberCounters,
}

/// The MagPen loop's topics: four it publishes, the reference it reads.
#[derive(Debug)]
pub struct MagPenTopics {
    pen: Publisher<MagPenPenSample>,
    plan: Publisher<MagPenPlanSample>,
    command: Publisher<MagPenCommandSample>,
    status: Publisher<MagPenStatusSample>,
    reference: Subscriber<MagPenReferenceSample>,
    last_rejected: Option<InvalidReference>,
}

impl MagPenTopics {
    /// Opens (or creates) `ROOT/magpen/*`. The reference subscriber takes the service's
    /// history: a reference sent before the host started is still received.
    pub fn open(bus: &Bus) -> Result<Self, IpcError> {
        Ok(Self {
            pen: bus.publisher()?,
            plan: bus.publisher()?,
            command: bus.publisher()?,
            status: bus.publisher()?,
            reference: bus.subscriber()?,
            last_rejected: None,
        })
    }

    /// Publishes a pen sample; returns its `seq`.
    pub fn publish_pen(&mut self, s: &MagPenPenSample) -> Result<u64, IpcError> {
        self.pen.publish(s)
    }

    /// Publishes a plan; returns its `seq`.
    pub fn publish_plan(&mut self, s: &MagPenPlanSample) -> Result<u64, IpcError> {
        self.plan.publish(s)
    }

    /// Publishes a stage command; returns its `seq`.
    pub fn publish_command(&mut self, s: &MagPenCommandSample) -> Result<u64, IpcError> {
        self.command.publish(s)
    }

    /// Publishes a status with `ipc_dropped` set to [`Self::ipc_dropped`]; returns its `seq`.
    pub fn publish_status(&mut self, s: &MagPenStatusSample) -> Result<u64, IpcError> {
        let mut s = *s;
        s.ipc_dropped = self.ipc_dropped();
        self.status.publish(&s)
    }

    /// The newest valid reference that arrived since the last call, if any. Invalid ones are
    /// skipped, counted and kept in [`Self::last_rejected_reference`]. Validation happens in
    /// shared memory; only the accepted path is copied (one allocation per new reference).
    pub fn take_reference(&mut self) -> Result<Option<Reference>, IpcError> {
        let mut newest = None;
        loop {
            let mut verdict = None;
            let got = self.reference.receive_with(|s| {
                verdict = Some(s.validate().map(|points| Reference {
                    seq: s.seq,
                    points: points.to_vec(),
                    closed: s.closed == 1,
                }));
            })?;
            if !got {
                break;
            }
            match verdict {
                Some(Ok(r)) => newest = Some(r),
                Some(Err(e)) => {
                    self.reference.rejected += 1;
                    self.last_rejected = Some(e);
                }
                None => {}
            }
        }
        Ok(newest)
    }

    /// Why the last rejected reference was rejected.
    pub fn last_rejected_reference(&self) -> Option<InvalidReference> {
        self.last_rejected
    }

    /// Every counter.
    pub fn counters(&self) -> MagPenCounters {
        MagPenCounters {
            pen: self.pen.counters(),
            plan: self.plan.counters(),
            command: self.command.counters(),
            status: self.status.counters(),
            reference: self.reference.counters(),
        }
    }

    /// Samples the host could not deliver on its four topics (dropped + failed).
    pub fn ipc_dropped(&self) -> u64 {
        let c = self.counters();
        [c.pen, c.plan, c.command, c.status]
            .iter()
            .map(PublisherCounters::lost)
            .fold(0, u64::saturating_add)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicUsize;

    fn unique_root() -> String {
        static N: AtomicUsize = AtomicUsize::new(0);
        format!(
            "test-{}-u{}/haptics",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        )
    }

    #[test]
    fn roots_are_checked() {
        for bad in ["", "/haptics", "haptics/", "a//b", "with space"] {
            assert!(
                matches!(Bus::new(bad), Err(IpcError::BadRoot { .. })),
                "{bad:?}"
            );
        }
        let e = Bus::new("").unwrap_err();
        assert!(e.to_string().contains("empty"), "{e}");
    }

    #[test]
    fn topic_sets_are_send() {
        fn is_send<T: Send>() {}
        is_send::<OmniTopics>();
        is_send::<MagPenTopics>();
        is_send::<Bus>();
    }

    #[test]
    fn the_monotonic_clock_moves_forward() {
        let a = monotonic_ns();
        std::thread::sleep(Duration::from_millis(2));
        let b = monotonic_ns();
        assert!(a > 0 && b >= a + 1_000_000, "{a} {b}");
    }

    #[test]
    fn a_second_publisher_on_a_host_topic_is_refused_naming_root_topic_and_process() {
        let root = unique_root();
        let first = Bus::with_name(&root, "haptics test-first").unwrap();
        let publisher = first.publisher::<OmniPoseSample>().unwrap();
        // Another node (as another host would have), same root.
        let second = Bus::with_name(&root, "haptics test-second").unwrap();
        let e = second.publisher::<OmniPoseSample>().unwrap_err();
        let IpcError::AlreadyPublished {
            root: r,
            topic,
            other,
        } = &e
        else {
            panic!("{e:?}");
        };
        assert_eq!((r.as_str(), *topic), (root.as_str(), "omni/pose"));
        let other = other.as_ref().expect("the other publisher's process");
        assert_eq!(other.pid, Some(std::process::id() as i32), "{other:?}");
        assert_eq!(other.node.as_deref(), Some("haptics test-first"));
        assert!(!other.dead);
        let message = e.to_string();
        for part in [
            root.as_str(),
            "omni/pose",
            "haptics test-first",
            &format!("pid {}", std::process::id()),
        ] {
            assert!(message.contains(part), "{part:?} not in {message}");
        }
        // The same bus cannot have two either.
        assert!(matches!(
            first.publisher::<OmniPoseSample>(),
            Err(IpcError::AlreadyPublished { .. })
        ));
        // Subscribers are not limited by it.
        let _sub = second.subscriber::<OmniPoseSample>().unwrap();
        // Once the first is gone, the topic is free again.
        drop(publisher);
        let mut p = second.publisher::<OmniPoseSample>().unwrap();
        assert_eq!(p.publish(&OmniPoseSample::ZERO).unwrap(), 0);
    }

    #[test]
    fn a_second_host_topic_set_is_refused_and_the_first_goes_on() {
        let root = unique_root();
        let first_bus = Bus::with_name(&root, "haptics omni").unwrap();
        let mut first = OmniTopics::open(&first_bus).unwrap();
        let second_bus = Bus::new(&root).unwrap();
        let e = OmniTopics::open(&second_bus).unwrap_err();
        assert!(
            matches!(
                &e,
                IpcError::AlreadyPublished {
                    topic: "omni/frame",
                    ..
                }
            ),
            "{e:?}"
        );
        assert!(e.to_string().contains("\"haptics omni\""), "{e}");
        // The refused one took nothing: the first still publishes on every topic.
        assert_eq!(first.publish_pose(&OmniPoseSample::ZERO).unwrap(), 0);
        assert_eq!(first.publish_status(&OmniStatusSample::ZERO).unwrap(), 0);
        drop(first);
        OmniTopics::open(&second_bus).unwrap();

        let magpen = MagPenTopics::open(&first_bus).unwrap();
        let e = MagPenTopics::open(&second_bus).unwrap_err();
        assert!(
            matches!(
                &e,
                IpcError::AlreadyPublished {
                    topic: "magpen/pen",
                    ..
                }
            ),
            "{e:?}"
        );
        drop(magpen);
        MagPenTopics::open(&second_bus).unwrap();
    }

    #[test]
    fn inputs_admit_several_senders() {
        let root = unique_root();
        let host = Bus::new(&root).unwrap();
        let mut intents = host.subscriber_with_history::<OmniIntentSample>(0).unwrap();
        let apps: Vec<Bus> = (0..INPUT_PUBLISHERS)
            .map(|_| Bus::new(&root).unwrap())
            .collect();
        let mut senders: Vec<_> = apps
            .iter()
            .map(|a| a.publisher::<OmniIntentSample>().unwrap())
            .collect();
        for s in &mut senders {
            s.publish(&OmniIntentSample::new(0, 0, [0.0; 3])).unwrap();
        }
        let mut n = 0;
        while intents.receive().unwrap().is_some() {
            n += 1;
        }
        assert_eq!(n, INPUT_PUBLISHERS);
        // Beyond the limit: the ordinary publisher error, not "another host".
        let e = host.publisher::<OmniIntentSample>().unwrap_err();
        assert!(matches!(e, IpcError::Publisher { .. }), "{e:?}");
    }

    #[test]
    fn a_host_topic_created_with_room_for_more_publishers_still_gets_one() {
        // A participant with other port limits (an older build) created the service first.
        let root = unique_root();
        let bus = Bus::with_name(&root, "haptics first").unwrap();
        let q = OmniPoseSample::QOS;
        let name = ServiceName::new(&bus.service_name(OmniPoseSample::TOPIC)).unwrap();
        let _service = bus
            .node()
            .service_builder(&name)
            .publish_subscribe::<OmniPoseSample>()
            .enable_safe_overflow(q.safe_overflow)
            .subscriber_max_buffer_size(q.buffer)
            .history_size(q.history)
            .max_publishers(4)
            .max_subscribers(q.max_subscribers)
            .create()
            .unwrap();
        let first = bus.publisher::<OmniPoseSample>().unwrap();
        let second = Bus::with_name(&root, "haptics second").unwrap();
        let e = second.publisher::<OmniPoseSample>().unwrap_err();
        let IpcError::AlreadyPublished { other, .. } = &e else {
            panic!("{e:?}");
        };
        // It names the first publisher's node, not the refused port's own.
        let other = other.as_ref().unwrap();
        assert_eq!(other.node.as_deref(), Some("haptics first"), "{other:?}");
        assert_eq!(other.pid, Some(std::process::id() as i32));
        drop(first);
        Bus::new(&root)
            .unwrap()
            .publisher::<OmniPoseSample>()
            .unwrap();
    }

    #[test]
    fn node_names_are_checked() {
        let e = Bus::with_name(&unique_root(), &"x".repeat(200)).unwrap_err();
        assert!(matches!(e, IpcError::NodeName { .. }), "{e:?}");
    }

    #[test]
    fn seq_is_stamped_and_gaps_are_counted() {
        let bus = Bus::new(&unique_root()).unwrap();
        let mut publisher = bus.publisher::<OmniStatusSample>().unwrap();
        let mut subscriber = bus.subscriber::<OmniStatusSample>().unwrap();
        let mut status = OmniStatusSample::ZERO;
        status.seq = 999; // ignored
        status.loop_hz = 1000.0;
        assert_eq!(publisher.publish(&status).unwrap(), 0);
        let got = subscriber.receive().unwrap().unwrap();
        assert_eq!(got.seq, 0);
        assert_eq!(got.loop_hz, 1000.0);
        // The subscriber stalls: the state topic's buffer overwrites the oldest samples.
        let buffer = OmniStatusSample::QOS.buffer as u64;
        for _ in 0..buffer + 20 {
            publisher.publish(&status).unwrap();
        }
        let mut n = 0;
        let mut last = 0;
        while let Some(s) = subscriber.receive().unwrap() {
            n += 1;
            last = s.seq;
        }
        assert_eq!((n, last), (buffer, buffer + 20));
        let c = subscriber.counters();
        assert_eq!((c.received, c.missed), (buffer + 1, 20));
        assert_eq!(publisher.counters().published, buffer + 21);
        assert_eq!(publisher.counters().dropped, 0);
    }
}
