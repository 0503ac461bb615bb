//! The Playground's physics as named rules (spec §1.6–1.7), applied object by object in index
//! order once per step (and once at reset, with the gripper open): [`grow`], then
//! [`grasp_or_release`], then [`carry`].

use super::{AGENT_SIZE, ARENA, GROW_CAP, GROW_STEP, N_OBJECTS, Object, clip, dist};
use crate::grammar::TypeClass;

/// Growth (spec §1.7): an animal grows by [`GROW_STEP`] for every supply (food or water) that
/// touches it, a plant for every water; capped at [`GROW_CAP`]. Touching means centre distance
/// below the mean of the two sizes. Supplies are not used up; other types never grow. Objects
/// before `i` have already been updated this step (a carried supply touches where it was
/// carried to), as in the authors' loop.
#[inline]
pub fn grow(objects: &mut [Object; N_OBJECTS], i: usize) {
    let class = objects[i].ty.class();
    if !matches!(class, TypeClass::Animal | TypeClass::Plant) {
        return;
    }
    for j in 0..N_OBJECTS {
        let s = objects[j];
        let feeds = match class {
            TypeClass::Animal => s.ty.is_supply(),
            _ => s.ty.is_water(),
        };
        let o = &mut objects[i];
        if feeds && dist(s.pos, o.pos) < (o.size + s.size) / 2.0 {
            o.size = (o.size + GROW_STEP).min(GROW_CAP);
        }
    }
}

/// Contact, grasp and release (spec §1.6): the gripper is level-triggered. An object in contact
/// with the agent (centre distance below the mean of its size and [`AGENT_SIZE`]) is grasped
/// while the gripper is closed and nothing is held — so moving onto an object with the gripper
/// already closed grasps it, and of two objects under the agent the lowest index wins; the
/// held object is released on the first step with the gripper open.
#[inline]
pub fn grasp_or_release(o: &mut Object, agent: [f64; 2], closed: bool, holding: &mut bool) {
    if dist(o.pos, agent) >= (o.size + AGENT_SIZE) / 2.0 {
        return;
    }
    if *holding {
        if o.grasped && !closed {
            o.grasped = false;
            *holding = false;
        }
    } else if closed {
        o.grasped = true;
        *holding = true;
    }
}

/// Carrying: a grasped object sits at the agent's position, clipped to the arena.
#[inline]
pub fn carry(o: &mut Object, agent: [f64; 2]) {
    if o.grasped {
        o.pos = [clip(agent[0], -ARENA, ARENA), clip(agent[1], -ARENA, ARENA)];
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::super::*;
    use crate::grammar::{Colour, ObjType};

    pub(crate) fn obj(ty: &str, pos: [f64; 2], size: f64) -> Object {
        Object {
            ty: ObjType::from_name(ty).unwrap(),
            colour: Colour::Red,
            rgb: [0.6, 0.05, 0.05],
            size,
            pos,
            grasped: false,
        }
    }

    pub(crate) fn far(ty: &str, k: f64) -> Object {
        obj(ty, [-1.0 + k * 0.01, -1.0], 0.2)
    }

    #[test]
    fn grasp_by_moving_onto_an_object_with_gripper_already_closed() {
        let mut pg = Playground::new([
            obj("cat", [0.3, 0.0], 0.25),
            far("lamp", 0.0),
            far("door", 50.0),
        ]);
        pg.step([0.0, 0.0, 1.0]); // close far from the cat
        assert!(!pg.objects()[0].grasped);
        pg.step([1.0, 0.0, 1.0]); // now at 0.15: distance 0.15 ≥ 0.15, not yet
        assert!(!pg.objects()[0].grasped);
        pg.step([1.0, 0.0, 1.0]); // at 0.30: contact, closed → grasped
        assert!(pg.objects()[0].grasped);
        // Carried.
        pg.step([0.0, 1.0, 1.0]);
        assert_eq!(pg.objects()[0].pos, pg.agent());
        let o = pg.observation();
        assert_eq!(o[obj_offset(0) + OFF_GRASPED], 1.0);
        // Release on the first open step.
        pg.step([0.0, 0.0, -0.5]);
        assert!(!pg.objects()[0].grasped);
        pg.step([1.0, 0.0, 0.0]);
        assert_ne!(pg.objects()[0].pos, pg.agent());
    }

    #[test]
    fn lowest_index_wins_when_two_objects_are_under_the_agent() {
        let mut pg = Playground::new([
            obj("cat", [0.01, 0.0], 0.25),
            obj("dog", [0.0, 0.01], 0.25),
            far("door", 0.0),
        ]);
        pg.step([0.0, 0.0, 1.0]);
        assert!(pg.objects()[0].grasped);
        assert!(!pg.objects()[1].grasped);
        let mut pg = Playground::new([
            far("door", 0.0),
            obj("dog", [0.0, 0.01], 0.25),
            obj("cat", [0.01, 0.0], 0.25),
        ]);
        pg.step([0.0, 0.0, 1.0]);
        assert!(pg.objects()[1].grasped && !pg.objects()[2].grasped);
    }

    #[test]
    fn plants_grow_with_water_only_animals_with_either() {
        // A plant touching food does not grow; touching water it does.
        let mut pg = Playground::new([
            obj("tree", [0.8, 0.8], 0.2),
            obj("food", [0.8, 0.9], 0.2),
            far("door", 0.0),
        ]);
        let s0 = pg.objects()[0].size;
        assert_eq!(s0, 0.2, "reset never grows a plant with food");
        pg.step([0.0, 0.0, -1.0]);
        assert_eq!(pg.objects()[0].size, s0);
        let mut pg = Playground::new([
            obj("tree", [0.8, 0.8], 0.2),
            obj("water", [0.8, 0.9], 0.2),
            far("door", 0.0),
        ]);
        // The reset update already grows once (the scene was built touching).
        assert!((pg.objects()[0].size - 0.24).abs() < 1e-12);
        pg.step([0.0, 0.0, -1.0]);
        assert!((pg.objects()[0].size - 0.28).abs() < 1e-12);
        for food_or_water in ["food", "water"] {
            let mut pg = Playground::new([
                far("door", 0.0),
                obj("dog", [0.8, 0.8], 0.2),
                obj(food_or_water, [0.8, 0.9], 0.2),
            ]);
            let before = pg.objects()[1].size;
            pg.step([0.0, 0.0, -1.0]);
            assert!(
                (pg.objects()[1].size - before - 0.04).abs() < 1e-12,
                "{food_or_water}"
            );
        }
    }

    #[test]
    fn growth_caps_at_point_34_and_supplies_stack() {
        let mut pg = Playground::new([
            obj("dog", [0.8, 0.8], 0.2),
            obj("food", [0.8, 0.85], 0.2),
            obj("water", [0.85, 0.8], 0.2),
        ]);
        // The reset update: two supplies → +0.08 at once.
        assert!((pg.objects()[0].size - 0.28).abs() < 1e-12);
        pg.step([0.0, 0.0, -1.0]);
        assert_eq!(pg.objects()[0].size, GROW_CAP);
        assert_eq!(GROW_CAP, 0.33999999999999997);
        for _ in 0..5 {
            pg.step([0.0, 0.0, -1.0]);
        }
        assert_eq!(pg.objects()[0].size, GROW_CAP);
        // Supplies are not used up and never grow.
        assert_eq!(pg.objects()[1].size, 0.2);
        assert_eq!(pg.objects()[2].size, 0.2);
    }

    #[test]
    fn furniture_never_grows() {
        let mut pg = Playground::new([
            obj("lamp", [0.8, 0.8], 0.2),
            obj("water", [0.8, 0.85], 0.2),
            far("food", 0.0),
        ]);
        pg.step([0.0, 0.0, -1.0]);
        assert_eq!(pg.objects()[0].size, 0.2);
    }
}
