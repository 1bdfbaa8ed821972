//! USB CDC-ACM serial link, shared by the board binaries: bytes from the host go to the device
//! application's `receive`, bytes from its `transmit` go to the host ([`HostApp`]).
//!
//! Full-speed device (64-byte bulk packets; a frame stream at 1 kHz is a small fraction of its
//! bandwidth), as the teensy4-bsp USB examples recommend for usb-device. Bytes taken
//! from the application but not yet accepted by the serial class wait in a one-packet buffer,
//! so none are lost when the host reads slowly; when it stops reading, the application's own
//! transmit queue fills and counts the frames it drops.

use firmware::app::{CoilHardware, MagPenApp, MagnetometerArray, OmniApp, StageHardware};
use teensy4_bsp::usbd::{BusAdapter, EndpointMemory, EndpointState, Instances, Speed};
use usb_device::LangID;
use usb_device::bus::UsbBusAllocator;
use usb_device::device::{
    StringDescriptors, UsbDevice, UsbDeviceBuilder, UsbDeviceState, UsbVidPid,
};
use usbd_serial::SerialPort;

/// USB IDs: pid.codes test VID/PID (0x1209/0x0001, "for testing only"); allocate a real PID
/// before shipping devices.
pub const VID_PID: UsbVidPid = UsbVidPid(0x1209, 0x0001);
/// Bytes of endpoint memory shared by all endpoints.
pub const ENDPOINT_MEMORY: usize = 1024;

/// Receive buffer of the serial class.
type RxStore = [u8; 256];
/// Transmit buffer of the serial class: eight packets (the application's queue holds the
/// frames; this only bridges the gaps between USB interrupts).
type TxStore = [u8; 512];

/// Static storage of the USB stack (lives in RTIC `init` locals).
pub struct UsbStorage {
    /// Endpoint I/O memory.
    pub memory: EndpointMemory<ENDPOINT_MEMORY>,
    /// Endpoint state for all endpoints.
    pub state: EndpointState,
    /// The bus allocator, set by [`UsbLink::new`].
    pub bus: Option<UsbBusAllocator<BusAdapter>>,
}

impl Default for UsbStorage {
    fn default() -> Self {
        Self::new()
    }
}

impl UsbStorage {
    /// Empty storage.
    pub const fn new() -> Self {
        Self {
            memory: EndpointMemory::new(),
            state: EndpointState::max_endpoints(),
            bus: None,
        }
    }
}

/// What the link needs from a device application: the two ends of its byte stream.
pub trait HostApp {
    /// Bytes from the host, received at `now_us`.
    fn receive(&mut self, now_us: u64, bytes: &[u8]);
    /// Moves queued bytes for the host into `out`; returns how many.
    fn transmit(&mut self, out: &mut [u8]) -> usize;
}

impl<M: MagnetometerArray, C: CoilHardware> HostApp for OmniApp<M, C> {
    fn receive(&mut self, now_us: u64, bytes: &[u8]) {
        OmniApp::receive(self, now_us, bytes);
    }

    fn transmit(&mut self, out: &mut [u8]) -> usize {
        OmniApp::transmit(self, out)
    }
}

impl<H: StageHardware> HostApp for MagPenApp<H> {
    fn receive(&mut self, now_us: u64, bytes: &[u8]) {
        MagPenApp::receive(self, now_us, bytes);
    }

    fn transmit(&mut self, out: &mut [u8]) -> usize {
        MagPenApp::transmit(self, out)
    }
}

/// The CDC serial device and the bytes in flight.
pub struct UsbLink {
    device: UsbDevice<'static, BusAdapter>,
    serial: SerialPort<'static, BusAdapter, RxStore, TxStore>,
    configured: bool,
    pending: [u8; 64],
    pending_start: usize,
    pending_len: usize,
}

impl UsbLink {
    /// Brings up USB1 as a CDC-ACM device named `product` (the string the host shows) with
    /// interrupts on (bind a task to `USB_OTG1`).
    ///
    /// # Panics
    /// Never with these constants (one string-descriptor set, a 64-byte control packet).
    #[allow(
        clippy::expect_used,
        reason = "usb-device refuses only other constants"
    )]
    pub fn new(usb: Instances<1>, storage: &'static mut UsbStorage, product: &'static str) -> Self {
        let adapter = BusAdapter::with_speed(usb, &storage.memory, &storage.state, Speed::LowFull);
        adapter.set_interrupts(true);
        let bus: &'static UsbBusAllocator<BusAdapter> =
            storage.bus.insert(UsbBusAllocator::new(adapter));
        let serial = SerialPort::new_with_store(bus, [0; 256], [0; 512]);
        let device = UsbDeviceBuilder::new(bus, VID_PID)
            .strings(&[StringDescriptors::new(LangID::EN_US)
                .manufacturer("shared-control")
                .product(product)])
            .expect("one string descriptor set fits")
            .device_class(usbd_serial::USB_CLASS_CDC)
            .max_packet_size_0(64)
            .expect("64 is a valid control packet size")
            .build();
        Self {
            device,
            serial,
            configured: false,
            pending: [0; 64],
            pending_start: 0,
            pending_len: 0,
        }
    }

    /// Services the USB device (call on every USB interrupt, and after queueing frames):
    /// handles bus events, passes received bytes to the application and moves queued bytes
    /// to the host as far as the endpoint accepts them.
    pub fn service(&mut self, now_us: u64, app: &mut impl HostApp) {
        if self.device.poll(&mut [&mut self.serial]) {
            if self.device.state() == UsbDeviceState::Configured {
                if !self.configured {
                    // imxrt-usbd needs this once per configuration.
                    self.device.bus().configure();
                }
                self.configured = true;
            } else {
                self.configured = false;
            }
        }
        if !self.configured {
            return;
        }
        let mut rx = [0u8; 64];
        while let Ok(n) = self.serial.read(&mut rx) {
            app.receive(now_us, &rx[..n]);
        }
        loop {
            if self.pending_len == 0 {
                self.pending_len = app.transmit(&mut self.pending);
                self.pending_start = 0;
                if self.pending_len == 0 {
                    break;
                }
            }
            let chunk = &self.pending[self.pending_start..self.pending_start + self.pending_len];
            match self.serial.write(chunk) {
                Ok(n) => {
                    self.pending_start += n;
                    self.pending_len -= n;
                }
                // WouldBlock: the endpoint is full; anything else: retry on the next service.
                Err(_) => break,
            }
        }
    }
}
