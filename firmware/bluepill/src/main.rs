//! smagrip firmware for the STM32F103C8 "blue pill", the paper's MCU: the MCU core
//! (`smagrip-mcu-core`, the code the host's emulator runs and tests) on this chip's
//! peripherals. Pin map and wiring: firmware/README.md.
//!
//! - heater MOSFET gate: PB6, TIM4 channel 1, 1 kHz PWM (0–1000 ‰);
//! - fan MOSFET gate: PB12, push-pull;
//! - thermistor divider: PA0, ADC1 channel 0, 12 bits;
//! - host link: USART1 (PA9 TX, PA10 RX) at 115200 8N1, the host's default;
//! - PC13 (the board's LED, active low): lit while a fault flag is set;
//! - independent watchdog, 500 ms: a hung main loop resets the chip, and a reset starts in
//!   the safe state (the core applies heater off, fan on at boot; until then the gate's
//!   pull-down keeps the MOSFET off).
//!
//! On the host this crate is an empty program (the peripherals exist only on the chip), so
//! `cargo test` in the workspace stays a host build.

#![cfg_attr(target_os = "none", no_std)]
#![cfg_attr(target_os = "none", no_main)]

#[cfg(not(target_os = "none"))]
fn main() {
    eprintln!(
        "smagrip-bluepill runs on the STM32F103: cargo build --release --target thumbv7m-none-eabi"
    );
}

#[cfg(target_os = "none")]
mod chip {
    extern crate alloc;

    use core::sync::atomic::{AtomicU32, Ordering};
    use cortex_m::peripheral::syst::SystClkSource;
    use cortex_m_rt::{entry, exception};
    use embedded_alloc::LlffHeap as Heap;
    use panic_halt as _;
    use smagrip_mcu_core::firmware::{self, Board, Firmware, TxQueue};
    use stm32f1xx_hal::{
        adc::Adc,
        gpio::{Analog, Output, PA0, PB12, PC13, PushPull},
        pac,
        prelude::*,
        rcc,
        serial::{Config, Rx, Tx},
        timer::{C1, PwmChannel, Tim4NoRemap},
        watchdog::IndependentWatchdog,
    };

    #[global_allocator]
    static HEAP: Heap = Heap::empty();
    const HEAP_BYTES: usize = 4096;

    /// Milliseconds since boot, counted by SysTick.
    static MILLIS: AtomicU32 = AtomicU32::new(0);

    #[exception]
    fn SysTick() {
        MILLIS.fetch_add(1, Ordering::Relaxed);
    }

    struct BluePill {
        heater: PwmChannel<pac::TIM4, C1>,
        fan: PB12<Output<PushPull>>,
        led: PC13<Output<PushPull>>,
        adc: Adc<pac::ADC1>,
        thermistor_pin: PA0<Analog>,
        tx: Tx<pac::USART1>,
        queue: TxQueue,
    }

    impl Board for BluePill {
        fn now_ms(&self) -> u32 {
            MILLIS.load(Ordering::Relaxed)
        }

        // One channel (Config::paper_board): `_channel` is always 0.
        fn apply(&mut self, _channel: usize, duty_permille: u16, fan: bool) {
            let max = u32::from(self.heater.get_max_duty());
            let duty = u32::from(duty_permille.min(1000)) * max / 1000;
            self.heater.set_duty(duty as u16);
            if fan {
                self.fan.set_high();
            } else {
                self.fan.set_low();
            }
        }

        fn applied(&self, _channel: usize) -> (u16, bool) {
            // Read back from the timer's compare register and the pin's output latch.
            let max = u32::from(self.heater.get_max_duty()).max(1);
            let permille = u32::from(self.heater.get_duty()) * 1000 / max;
            (permille as u16, self.fan.is_set_high())
        }

        fn read_adc(&mut self, _channel: usize) -> u32 {
            // A conversion that fails reads as an open thermistor: the safe interpretation.
            let counts: u16 = self.adc.read(&mut self.thermistor_pin).unwrap_or(4095);
            u32::from(counts)
        }

        fn write(&mut self, bytes: &[u8]) {
            self.queue.push(bytes);
        }
    }

    impl BluePill {
        /// Hand queued bytes to the UART while it takes them (never waits).
        fn flush_some(&mut self) {
            let tx = &mut self.tx;
            self.queue.drain_into(|b| tx.write_u8(b).is_ok());
        }

        fn show_faults(&mut self, flags: u32) {
            if flags != 0 {
                self.led.set_low();
            } else {
                self.led.set_high();
            }
        }
    }

    /// Why the chip restarted (RCC_CSR), for the hello's firmware string; then cleared.
    fn reset_reason(rcc: &pac::RCC) -> &'static str {
        let csr = rcc.csr().read();
        let why = if csr.iwdgrstf().bit_is_set() {
            "watchdog"
        } else if csr.porrstf().bit_is_set() {
            "power-on"
        } else if csr.pinrstf().bit_is_set() {
            "reset pin"
        } else if csr.sftrstf().bit_is_set() {
            "software"
        } else {
            "other"
        };
        rcc.csr().modify(|_, w| w.rmvf().set_bit());
        why
    }

    #[entry]
    fn main() -> ! {
        {
            use core::mem::MaybeUninit;
            static mut HEAP_MEM: [MaybeUninit<u8>; HEAP_BYTES] =
                [MaybeUninit::uninit(); HEAP_BYTES];
            // SAFETY: called once, before anything allocates.
            unsafe { HEAP.init(&raw mut HEAP_MEM as usize, HEAP_BYTES) }
        }
        let (Some(dp), Some(mut cp)) = (pac::Peripherals::take(), cortex_m::Peripherals::take())
        else {
            // Taken twice cannot happen at the entry point; never heat.
            loop {
                cortex_m::asm::wfi();
            }
        };
        let reason = reset_reason(&dp.RCC);
        let mut flash = dp.FLASH.constrain();
        let mut rcc = dp.RCC.freeze(
            rcc::Config::hse(8.MHz())
                .sysclk(72.MHz())
                .pclk1(36.MHz())
                .adcclk(12.MHz()),
            &mut flash.acr,
        );
        let mut afio = dp.AFIO.constrain(&mut rcc);
        let mut gpioa = dp.GPIOA.split(&mut rcc);
        let mut gpiob = dp.GPIOB.split(&mut rcc);
        let mut gpioc = dp.GPIOC.split(&mut rcc);

        let heater_pin = gpiob.pb6.into_alternate_push_pull(&mut gpiob.crl);
        let mut heater = dp
            .TIM4
            .pwm_hz::<Tim4NoRemap, _, _>(heater_pin, &mut afio.mapr, 1.kHz(), &mut rcc)
            .split();
        heater.set_duty(0);
        heater.enable();
        let fan = gpiob.pb12.into_push_pull_output(&mut gpiob.crh);
        let led = gpioc.pc13.into_push_pull_output(&mut gpioc.crh);
        let adc = Adc::new(dp.ADC1, &mut rcc);
        let thermistor_pin = gpioa.pa0.into_analog(&mut gpioa.crl);
        let tx_pin = gpioa.pa9.into_alternate_push_pull(&mut gpioa.crh);
        let rx_pin = gpioa.pa10;
        let serial = dp.USART1.serial(
            (tx_pin, rx_pin),
            Config::default().baudrate(115_200.bps()),
            &mut rcc,
        );
        let (tx, mut rx): (Tx<pac::USART1>, Rx<pac::USART1>) = serial.split();

        // 1 ms SysTick from the 72 MHz core clock.
        cp.SYST.set_clock_source(SystClkSource::Core);
        cp.SYST.set_reload(72_000 - 1);
        cp.SYST.clear_current();
        cp.SYST.enable_interrupt();
        cp.SYST.enable_counter();

        let mut watchdog = IndependentWatchdog::new(dp.IWDG);
        watchdog.start(500.millis());

        let mut board = BluePill {
            heater,
            fan,
            led,
            adc,
            thermistor_pin,
            tx,
            queue: TxQueue::default(),
        };
        // The divider of the README's wiring (10 kΩ NTC, Beta 3950, 10 kΩ).
        let config = firmware::Config::paper_board(alloc::format!(
            "smagrip-bluepill {} (reset: {reason})",
            env!("CARGO_PKG_VERSION")
        ));
        let mut fw = Firmware::boot(config, &mut board);
        let mut received = [0u8; 32];
        loop {
            let mut n = 0;
            while n < received.len() {
                match rx.read() {
                    Ok(b) => {
                        received[n] = b;
                        n += 1;
                    }
                    Err(_) => break,
                }
            }
            if n > 0 {
                fw.receive(&mut board, &received[..n]);
            }
            fw.poll(&mut board);
            board.show_faults(fw.flags());
            board.flush_some();
            watchdog.feed();
        }
    }
}
