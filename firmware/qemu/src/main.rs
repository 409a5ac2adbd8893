//! The MCU core on QEMU's `stm32vldiscovery` machine (an STM32F100, the F1 family's USART), for a
//! smoke test of the real firmware logic, compiled for the chip, against the real daemon:
//! `qemu-system-arm -M stm32vldiscovery -nographic -serial pty -kernel smagrip-qemu`, then
//! `smagrip serve --serial-port /dev/pts/N` (tests/qemu.rs).
//!
//! QEMU 7.2 models this machine's Cortex-M3, SysTick, NVIC and USARTs, and nothing else: RCC,
//! GPIO, timers, ADC and the watchdog are "unimplemented devices" (reads 0, writes ignored), so
//! the HAL's clock set-up would wait forever for the HSE to be ready. This board therefore talks
//! to USART1 through its registers (the F1 layout) and stands in for the rest: the heater and
//! fan outputs are two variables, and the ADC reads a first-order thermal model of the spring
//! heated by that duty and cooled (harder with the fan) towards 25 °C — "a simulated sensor in
//! place of the ADC". On the host it is an empty program.

#![cfg_attr(target_os = "none", no_std)]
#![cfg_attr(target_os = "none", no_main)]

#[cfg(not(target_os = "none"))]
fn main() {
    eprintln!(
        "smagrip-qemu runs in qemu-system-arm -M stm32vldiscovery: cargo build --release --target thumbv7m-none-eabi"
    );
}

#[cfg(target_os = "none")]
mod chip {
    extern crate alloc;

    use core::ptr::{read_volatile, write_volatile};
    use core::sync::atomic::{AtomicU32, Ordering};
    use cortex_m::peripheral::syst::SystClkSource;
    use cortex_m_rt::{entry, exception};
    use embedded_alloc::LlffHeap as Heap;
    use panic_halt as _;
    use smagrip_mcu_core::firmware::{self, Board, Firmware, TxQueue};
    use smagrip_mcu_core::thermistor::Thermistor;

    #[global_allocator]
    static HEAP: Heap = Heap::empty();
    const HEAP_BYTES: usize = 2048;

    static MILLIS: AtomicU32 = AtomicU32::new(0);

    unsafe extern "C" {
        fn DefaultHandler();
    }

    /// The STM32F100's 61 interrupt vectors (cortex-m-rt's `device` mode wants them from the
    /// device crate; there is no PAC here): all the default handler.
    #[unsafe(link_section = ".vector_table.interrupts")]
    #[unsafe(no_mangle)]
    static __INTERRUPTS: [unsafe extern "C" fn(); 61] = [DefaultHandler; 61];

    #[exception]
    fn SysTick() {
        MILLIS.fetch_add(1, Ordering::Relaxed);
    }

    /// USART1 of the F1 family (QEMU's stm32f2xx-usart has the same layout).
    const USART1: usize = 0x4001_3800;
    const SR: usize = USART1;
    const DR: usize = USART1 + 0x04;
    const BRR: usize = USART1 + 0x08;
    const CR1: usize = USART1 + 0x0C;
    const SR_RXNE: u32 = 1 << 5;
    const SR_TXE: u32 = 1 << 7;
    const CR1_UE: u32 = 1 << 13;
    const CR1_TE: u32 = 1 << 3;
    const CR1_RE: u32 = 1 << 2;

    fn reg(addr: usize) -> *mut u32 {
        addr as *mut u32
    }

    /// The spring, as a first-order heat balance (values of the paper's spring).
    struct Spring {
        temp_c: f64,
    }

    impl Spring {
        const HEAT_CAPACITY_J_PER_K: f64 = 0.89;
        const LOSS_FAN_OFF_W_PER_K: f64 = 0.0177;
        const LOSS_FAN_ON_W_PER_K: f64 = 0.104;
        const HEATER_W: f64 = 2.0;
        const AMBIENT_C: f64 = 25.0;

        fn step(&mut self, duty_permille: u16, fan: bool, dt_s: f64) {
            let loss = if fan {
                Self::LOSS_FAN_ON_W_PER_K
            } else {
                Self::LOSS_FAN_OFF_W_PER_K
            };
            let power = Self::HEATER_W * f64::from(duty_permille) / 1000.0;
            let d = (power - loss * (self.temp_c - Self::AMBIENT_C)) / Self::HEAT_CAPACITY_J_PER_K;
            self.temp_c += d * dt_s;
        }
    }

    struct QemuBoard {
        outputs: (u16, bool),
        spring: Spring,
        thermistor: Thermistor,
        queue: TxQueue,
    }

    impl Board for QemuBoard {
        fn now_ms(&self) -> u32 {
            MILLIS.load(Ordering::Relaxed)
        }

        // One channel (Config::paper_board): `_channel` is always 0.
        fn apply(&mut self, _channel: usize, duty_permille: u16, fan: bool) {
            self.outputs = (duty_permille.min(1000), fan);
        }

        fn applied(&self, _channel: usize) -> (u16, bool) {
            self.outputs
        }

        fn read_adc(&mut self, _channel: usize) -> u32 {
            // The divider's counts at the spring's temperature, as the real ADC would read them.
            self.thermistor.counts(self.spring.temp_c)
        }

        fn write(&mut self, bytes: &[u8]) {
            self.queue.push(bytes);
        }
    }

    impl QemuBoard {
        fn flush_some(&mut self) {
            // SAFETY: USART1's registers, this program's only user of them.
            self.queue.drain_into(|b| unsafe {
                let ready = read_volatile(reg(SR)) & SR_TXE != 0;
                if ready {
                    write_volatile(reg(DR), u32::from(b));
                }
                ready
            });
        }
    }

    #[entry]
    fn main() -> ! {
        {
            use core::mem::MaybeUninit;
            static mut HEAP_MEM: [MaybeUninit<u8>; HEAP_BYTES] =
                [MaybeUninit::uninit(); HEAP_BYTES];
            // SAFETY: once, before anything allocates.
            unsafe { HEAP.init(&raw mut HEAP_MEM as usize, HEAP_BYTES) }
        }
        let Some(mut cp) = cortex_m::Peripherals::take() else {
            loop {
                cortex_m::asm::wfi();
            }
        };
        // QEMU's machine runs its core at 24 MHz: SysTick every 1 ms.
        cp.SYST.set_clock_source(SystClkSource::Core);
        cp.SYST.set_reload(24_000 - 1);
        cp.SYST.clear_current();
        cp.SYST.enable_interrupt();
        cp.SYST.enable_counter();
        // SAFETY: USART1's registers: 115200 Bd at 24 MHz, transmitter and receiver on.
        unsafe {
            write_volatile(reg(BRR), 24_000_000 / 115_200);
            write_volatile(reg(CR1), CR1_UE | CR1_TE | CR1_RE);
        }
        let config = firmware::Config::paper_board(alloc::format!(
            "smagrip-qemu {} (stm32vldiscovery)",
            env!("CARGO_PKG_VERSION")
        ));
        let mut board = QemuBoard {
            outputs: firmware::SAFE,
            spring: Spring { temp_c: 25.0 },
            thermistor: config.thermistor,
            queue: TxQueue::default(),
        };
        let mut fw = Firmware::boot(config, &mut board);
        let mut last_ms = board.now_ms();
        let mut received = [0u8; 32];
        loop {
            let mut n = 0;
            // SAFETY: USART1's registers.
            while n < received.len() && unsafe { read_volatile(reg(SR)) } & SR_RXNE != 0 {
                received[n] = unsafe { read_volatile(reg(DR)) } as u8;
                n += 1;
            }
            if n > 0 {
                fw.receive(&mut board, &received[..n]);
            }
            let now = board.now_ms();
            let dt_ms = now.wrapping_sub(last_ms);
            if dt_ms > 0 {
                last_ms = now;
                let (duty, fan) = board.outputs;
                board.spring.step(duty, fan, f64::from(dt_ms) / 1000.0);
            }
            fw.poll(&mut board);
            board.flush_some();
        }
    }
}
