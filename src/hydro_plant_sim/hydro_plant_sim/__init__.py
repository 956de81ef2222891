"""hydro_plant_sim: the software-in-the-loop plant (valve, hoses, cylinder, chain, sensors)."""
