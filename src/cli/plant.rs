//! `smagrip plant`: print the effective plant file and its derived quantities.

use super::PlantArg;
use clap::Args;

#[derive(Args, Debug)]
pub struct PlantArgs {
    #[command(flatten)]
    pub plant: PlantArg,
}

pub fn run(args: PlantArgs) -> anyhow::Result<()> {
    let p = args.plant.load()?;
    print!("{}", p.to_toml_string());
    println!();
    println!("# derived");
    println!(
        "# heat capacity m·c        = {:.4} J/K",
        p.heat_capacity_j_per_k()
    );
    for fan in [false, true] {
        println!(
            "# fan {:<3}: h·A = {:.5} W/K, tau = {:.1} s, 100 % duty settles at {:.1} °C",
            if fan { "on" } else { "off" },
            p.conductance_w_per_k(fan),
            p.time_constant_s(fan),
            p.steady_state_c(100.0, fan)
        );
    }
    for sp in [35.0, 50.0, 70.0] {
        let duty = (sp - p.environment.ambient_c) * p.conductance_w_per_k(false)
            / p.heater.power_at_full_duty_w
            * 100.0;
        println!("# holding {sp:.0} °C needs {duty:.1} % mean duty (fan off)");
    }
    Ok(())
}
