//! Particle storage, structure of arrays: owned particles first, then ghosts.
//!
//! Ghosts are copies of particles owned by other ranks that lie within the kernel support
//! of this rank's particles (see [`crate::parallel::decomposition`]); they are read, never integrated.
//!
//! Every field is declared once, in the [`particle_fields!`] table below: its type, its
//! name in snapshots (if written) and whether ghosts are refreshed when the neighbour
//! lists are reused. Packing for migration and halos, snapshots, resume and the refresh
//! all follow from that table. A field only one scheme needs is declared by that scheme
//! as a [`SchemeField`] (a scalar, see [`Particles::declare`]), not here.
use nalgebra::SVector;

/// How a field's values are stored in a snapshot (`particles.vtkhdf`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColumnKind {
    F64,
    I64,
    I32,
    U8,
}

/// One column of a snapshot: its name, its components per particle and its type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ColumnSpec {
    pub name: &'static str,
    pub components: usize,
    pub kind: ColumnKind,
    /// Read back on resume. A derived column (one the time loop recomputes from the
    /// others, such as the vorticity) is only written: a file without it resumes with 0.
    pub restored: bool,
}

/// A value a particle field can hold. Packed as f64 words for MPI (integers by bit
/// pattern, so every value travels exactly); in a snapshot, as f64 words by value that
/// the writer stores in the column's type, vectors with 3 components (zeros beyond D), as
/// VTK expects.
pub trait FieldValue: Copy + Send + Sync {
    /// Words of the packed form.
    const WORDS: usize;
    /// Snapshot column components and type.
    const COMPONENTS: usize;
    const KIND: ColumnKind;
    fn pack(&self, out: &mut Vec<f64>);
    fn unpack(words: &[f64]) -> Self;
    /// Appends the snapshot components as f64 values.
    fn pack_snapshot(&self, out: &mut Vec<f64>) {
        self.pack(out);
    }
    fn unpack_snapshot(words: &[f64]) -> Self {
        Self::unpack(words)
    }
    /// No component is NaN or infinite.
    fn is_finite(&self) -> bool {
        true
    }
}

impl FieldValue for f64 {
    const WORDS: usize = 1;
    const COMPONENTS: usize = 1;
    const KIND: ColumnKind = ColumnKind::F64;
    fn pack(&self, out: &mut Vec<f64>) {
        out.push(*self);
    }
    fn unpack(words: &[f64]) -> Self {
        words[0]
    }
    fn is_finite(&self) -> bool {
        f64::is_finite(*self)
    }
}

impl FieldValue for u64 {
    const WORDS: usize = 1;
    const COMPONENTS: usize = 1;
    const KIND: ColumnKind = ColumnKind::I64;
    fn pack(&self, out: &mut Vec<f64>) {
        out.push(f64::from_bits(*self));
    }
    fn unpack(words: &[f64]) -> Self {
        words[0].to_bits()
    }
    /// By value: exact below 2⁵³, far above [`MAX_SNAPSHOT_PARTICLES`].
    fn pack_snapshot(&self, out: &mut Vec<f64>) {
        out.push(*self as f64);
    }
    fn unpack_snapshot(words: &[f64]) -> Self {
        words[0] as u64
    }
}

impl FieldValue for bool {
    const WORDS: usize = 1;
    const COMPONENTS: usize = 1;
    const KIND: ColumnKind = ColumnKind::U8;
    fn pack(&self, out: &mut Vec<f64>) {
        out.push(if *self { 1.0 } else { 0.0 });
    }
    fn unpack(words: &[f64]) -> Self {
        words[0] != 0.0
    }
}

impl<const D: usize> FieldValue for SVector<f64, D> {
    const WORDS: usize = D;
    const COMPONENTS: usize = 3;
    const KIND: ColumnKind = ColumnKind::F64;
    fn pack(&self, out: &mut Vec<f64>) {
        out.extend_from_slice(self.as_slice());
    }
    fn unpack(words: &[f64]) -> Self {
        SVector::<f64, D>::from_column_slice(&words[..D])
    }
    fn pack_snapshot(&self, out: &mut Vec<f64>) {
        out.extend((0..3).map(|axis| if axis < D { self[axis] } else { 0.0 }));
    }
    fn unpack_snapshot(words: &[f64]) -> Self {
        SVector::<f64, D>::from_fn(|axis, _| words[axis])
    }
    fn is_finite(&self) -> bool {
        self.iter().all(|x| x.is_finite())
    }
}

/// Something done to several particle fields of different types, one at a time.
pub trait FieldVisitor {
    fn visit<T: FieldValue>(&mut self, field: &mut [T]);
}

/// A scalar per-particle field that one scheme declares for itself (WCSPH's dρ/dt,
/// ISPH's matrix row): it migrates and travels to ghosts like every field, and is
/// written to snapshots (and so restored on resume) if `snapshot` is set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SchemeField {
    pub name: &'static str,
    pub snapshot: bool,
}

/// Handle of a [`SchemeField`] in [`Particles`]: its index in the declaration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FieldId(pub usize);

/// Declares the shared particle fields once and derives from the list the structure of
/// arrays, the one-particle record, packing, gathering, reordering, snapshot columns and
/// the halo refresh. Each entry: `name: Type, WRITTEN, refresh | keep;` where WRITTEN is
/// `snapshot "column"` (written and restored on resume), `derived "column"` (written,
/// recomputed by the time loop) or `snapshot none` (never written).
macro_rules! particle_fields {
    ($(
        $(#[$doc:meta])*
        $name:ident : $ty:ty, $written:ident $column:tt, $refresh:ident;
    )*) => {
        /// Fields of every particle, one `Vec` each, indexed alike.
        #[derive(Debug, Clone, Default)]
        pub struct Particles<const D: usize> {
            $( $(#[$doc])* pub $name: Vec<$ty>, )*
            /// The fields a scheme declared ([`Particles::declare`]), one `Vec` each.
            scheme_fields: Vec<(SchemeField, Vec<f64>)>,
            owned: usize,
        }

        /// One particle's shared fields, for building particles.
        #[derive(Debug, Clone, Copy, PartialEq)]
        pub struct Particle<const D: usize> {
            $( pub $name: $ty, )*
        }

        impl<const D: usize> Particles<D> {
            /// Words of one particle in the packed form (shared and scheme fields).
            pub fn packed_len(&self) -> usize {
                0 $( + <$ty as FieldValue>::WORDS )* + self.scheme_fields.len()
            }

            /// Appends particle `i`'s fields to `buffer` as f64 words.
            pub fn pack(&self, i: usize, buffer: &mut Vec<f64>) {
                $( self.$name[i].pack(buffer); )*
                buffer.extend(self.scheme_fields.iter().map(|(_, values)| values[i]));
            }

            /// Appends a particle packed by [`Particles::pack`]; returns the words read.
            fn push_packed(&mut self, words: &[f64]) -> usize {
                let mut at = 0;
                $(
                    self.$name.push(<$ty as FieldValue>::unpack(&words[at..]));
                    at += <$ty as FieldValue>::WORDS;
                )*
                for (_, values) in &mut self.scheme_fields {
                    values.push(words[at]);
                    at += 1;
                }
                at
            }

            /// Copies particle `i`'s shared fields.
            pub fn get(&self, i: usize) -> Particle<D> {
                Particle { $( $name: self.$name[i], )* }
            }

            fn push(&mut self, p: Particle<D>) {
                $( self.$name.push(p.$name); )*
                for (_, values) in &mut self.scheme_fields {
                    values.push(0.0);
                }
            }

            fn truncate(&mut self, n: usize) {
                $( self.$name.truncate(n); )*
                for (_, values) in &mut self.scheme_fields {
                    values.truncate(n);
                }
            }

            /// Replaces the owned particles by `old[order[k]]` for k = 0.. (no ghosts present).
            pub fn reorder(&mut self, order: &[usize]) {
                debug_assert_eq!(self.ghosts(), 0);
                fn gather<T: Copy>(field: &mut Vec<T>, order: &[usize]) {
                    *field = order.iter().map(|&i| field[i]).collect();
                }
                $( gather(&mut self.$name, order); )*
                for (_, values) in &mut self.scheme_fields {
                    gather(values, order);
                }
                self.owned = order.len();
            }

            /// Hands each field marked `refresh` to `visitor`: what a step reads of
            /// ghosts while the lists are reused ([`crate::parallel::decomposition::Halo::refresh`]).
            pub fn visit_refreshed_fields(&mut self, visitor: &mut impl FieldVisitor) {
                $( particle_fields!(@refresh $refresh, self, visitor, $name); )*
            }

            /// Columns of a snapshot, in order: the shared fields written, then the
            /// scheme's.
            #[allow(clippy::vec_init_then_push)] // one push per declared field
            pub fn snapshot_columns(&self) -> Vec<ColumnSpec> {
                let mut columns = Vec::new();
                $( particle_fields!(@column $written $column, $ty, columns); )*
                columns.push(VELOCITY_COLUMN);
                columns.extend(
                    self.scheme_fields
                        .iter()
                        .filter(|(field, _)| field.snapshot)
                        .map(|(field, _)| ColumnSpec {
                            name: field.name,
                            components: 1,
                            kind: ColumnKind::F64,
                            restored: true,
                        }),
                );
                columns
            }

            /// Appends particle `i`'s snapshot words, column by column as
            /// [`Particles::snapshot_columns`] lists them.
            pub fn pack_snapshot(&self, i: usize, buffer: &mut Vec<f64>) {
                $( particle_fields!(@pack_snapshot $column, self, i, buffer, $name); )*
                buffer.extend_from_slice(&self.snapshot_velocity(i));
                buffer.extend(
                    self.scheme_fields
                        .iter()
                        .filter(|(field, _)| field.snapshot)
                        .map(|(_, values)| values[i]),
                );
            }

            /// Appends an owned particle from snapshot words (as
            /// [`Particles::pack_snapshot`] wrote them); fields not in snapshots are 0.
            pub fn push_snapshot(&mut self, words: &[f64]) {
                let mut at = 0;
                $(
                    let value = particle_fields!(@unpack_snapshot $column, $ty, words, at);
                    self.$name.push(value);
                )*
                self.set_last_from_snapshot_velocity(&words[at..at + 3]);
                at += 3;
                for (field, values) in &mut self.scheme_fields {
                    if field.snapshot {
                        values.push(words[at]);
                        at += 1;
                    } else {
                        values.push(0.0);
                    }
                }
                debug_assert_eq!(at, words.len());
                self.owned += 1;
            }

            /// Every value of particle `i`'s fields is finite.
            pub fn is_finite(&self, i: usize) -> bool {
                true $( && self.$name[i].is_finite() )*
                    && self.scheme_fields.iter().all(|(_, values)| values[i].is_finite())
            }

            /// Every value of the owned particles' fields is finite.
            pub fn all_finite(&self) -> bool {
                (0..self.owned).all(|i| self.is_finite(i))
            }
        }
    };
    (@refresh refresh, $self:ident, $visitor:ident, $name:ident) => {
        $visitor.visit(&mut $self.$name);
    };
    (@refresh keep, $self:ident, $visitor:ident, $name:ident) => {};
    (@column snapshot none, $ty:ty, $columns:ident) => {};
    (@column $written:ident $column:literal, $ty:ty, $columns:ident) => {
        $columns.push(ColumnSpec {
            name: $column,
            components: <$ty as FieldValue>::COMPONENTS,
            kind: <$ty as FieldValue>::KIND,
            restored: particle_fields!(@restored $written),
        });
    };
    (@restored snapshot) => { true };
    (@restored derived) => { false };
    (@pack_snapshot none, $self:ident, $i:ident, $buffer:ident, $name:ident) => {};
    (@pack_snapshot $column:literal, $self:ident, $i:ident, $buffer:ident, $name:ident) => {
        $self.$name[$i].pack_snapshot($buffer);
    };
    (@unpack_snapshot none, $ty:ty, $words:ident, $at:ident) => {
        <$ty as FieldValue>::unpack(&[0.0; 3])
    };
    (@unpack_snapshot $column:literal, $ty:ty, $words:ident, $at:ident) => {{
        let value = <$ty as FieldValue>::unpack_snapshot(&$words[$at..]);
        $at += <$ty as FieldValue>::COMPONENTS;
        value
    }};
}

particle_fields! {
    /// Written as the snapshot's `Points`.
    position: SVector<f64, D>, snapshot "points", refresh;
    /// In-plane velocity (D components); written with the axial one as `velocity`.
    velocity: SVector<f64, D>, snapshot none, refresh;
    /// Velocity normal to the plane (D = 2), carried by the in-plane motion and diffused
    /// by the viscous term: the Batchelor vortex's axial flow. No pressure gradient acts
    /// on it, and it moves no particle.
    axial_velocity: f64, snapshot none, refresh;
    density: f64, snapshot "density", refresh;
    mass: f64, snapshot "mass", keep;
    pressure: f64, snapshot "pressure", keep;
    /// Global particle id, fixed for the whole run (0 is the initial centre particle).
    id: u64, snapshot "id", keep;
    /// Dummy (boundary) particle: at rest, or with `domain.wall = "far_field"` moved by
    /// the time loop with the velocity it imposes ([`crate::boundary::far_field`]); no scheme moves
    /// it or changes its velocity.
    boundary: bool, snapshot "boundary", keep;
    /// dv/dt of the last step (the next step's time-step criterion; the WCSPH leapfrog's
    /// half-step kick).
    acceleration: SVector<f64, D>, snapshot "acceleration", keep;
    /// Axial vorticity ω of the current velocities ([`crate::physics::operators::vorticity`]),
    /// computed by the time loop for diagnostics and snapshots; no step reads it.
    vorticity: f64, derived "vorticity", keep;
}

/// The snapshot's `velocity`: the in-plane components, and in 2D the axial one as the
/// third, so that readers see the 3-vector of the flow.
const VELOCITY_COLUMN: ColumnSpec = ColumnSpec {
    name: "velocity",
    components: 3,
    kind: ColumnKind::F64,
    restored: true,
};

impl<const D: usize> Particles<D> {
    /// Particle `i`'s velocity as a snapshot writes it ([`VELOCITY_COLUMN`]).
    fn snapshot_velocity(&self, i: usize) -> [f64; 3] {
        let v = &self.velocity[i];
        std::array::from_fn(|axis| match axis {
            _ if axis < D => v[axis],
            2 => self.axial_velocity[i],
            _ => 0.0,
        })
    }

    /// Sets the last particle's velocities from a snapshot's `velocity`.
    fn set_last_from_snapshot_velocity(&mut self, words: &[f64]) {
        let last = self.velocity.len() - 1;
        self.velocity[last] = SVector::<f64, D>::from_fn(|axis, _| words[axis]);
        self.axial_velocity[last] = if D == 2 { words[2] } else { 0.0 };
    }
}

/// Most particles a snapshot can gather: MPI counts (and rank 0's displacements) are
/// 32-bit integers, and a particle's snapshot record (its rank included) takes at most
/// this many words. The case refuses larger lattices (`domain.rings`).
pub const MAX_SNAPSHOT_PARTICLES: usize = i32::MAX as usize / MAX_SNAPSHOT_WORDS;

/// Bound on a snapshot record's words (the rank included): the shared fields' 16 and the
/// rank's, and a few scheme fields ([`Particles::declare`] checks it).
pub const MAX_SNAPSHOT_WORDS: usize = 22;

impl<const D: usize> Particles<D> {
    /// Owned particles from a list (no ghosts, no scheme fields yet).
    pub fn from_particles(list: impl IntoIterator<Item = Particle<D>>) -> Self {
        let mut particles = Particles::default();
        for particle in list {
            particles.push(particle);
        }
        particles.owned = particles.len();
        particles
    }

    /// No particles, with the scheme fields `fields` (for [`Particles::push_snapshot`]).
    pub fn with_fields(fields: &[SchemeField]) -> Self {
        let mut particles = Particles::default();
        particles.declare(fields);
        particles
    }

    /// Adds a scheme's fields, zero for every particle present (a field already
    /// declared keeps its values). Snapshots, migration and halos carry them from here on.
    pub fn declare(&mut self, fields: &[SchemeField]) {
        for field in fields {
            if self.field_id(field.name).is_none() {
                self.scheme_fields.push((*field, vec![0.0; self.len()]));
            }
        }
        // A snapshot record: the columns and the owning rank.
        let words: usize = self.snapshot_columns().iter().map(|c| c.components).sum();
        assert!(
            words < MAX_SNAPSHOT_WORDS,
            "a snapshot record of {words} words and the rank's exceeds MAX_SNAPSHOT_WORDS"
        );
    }

    /// The handle of the scheme field named `name`, if declared.
    pub fn field_id(&self, name: &str) -> Option<FieldId> {
        self.scheme_fields
            .iter()
            .position(|(field, _)| field.name == name)
            .map(FieldId)
    }

    /// The values of a scheme field, owned particles then ghosts.
    pub fn field(&self, id: FieldId) -> &[f64] {
        &self.scheme_fields[id.0].1
    }

    pub fn field_mut(&mut self, id: FieldId) -> &mut [f64] {
        &mut self.scheme_fields[id.0].1
    }

    /// Owned plus ghost particles.
    pub fn len(&self) -> usize {
        self.id.len()
    }

    pub fn is_empty(&self) -> bool {
        self.id.is_empty()
    }

    /// Number of particles owned by this rank (indices `0..owned()`).
    pub fn owned(&self) -> usize {
        self.owned
    }

    /// Number of ghost particles (indices `owned()..len()`).
    pub fn ghosts(&self) -> usize {
        self.len() - self.owned
    }

    /// Appends particles packed by [`Particles::pack`] as owned (no ghosts may be
    /// present).
    pub fn push_owned_packed(&mut self, words: &[f64]) {
        debug_assert_eq!(
            self.ghosts(),
            0,
            "drop ghosts before adding owned particles"
        );
        let len = self.packed_len();
        for record in words.chunks_exact(len) {
            self.push_packed(record);
            self.owned += 1;
        }
    }

    /// Appends ghost copies packed by [`Particles::pack`].
    pub fn push_ghosts_packed(&mut self, words: &[f64]) {
        let len = self.packed_len();
        for record in words.chunks_exact(len) {
            self.push_packed(record);
        }
    }

    /// Removes every ghost.
    pub fn drop_ghosts(&mut self) {
        self.truncate(self.owned);
    }

    /// Keeps the owned particles for which `keep[i]` holds, in order (no ghosts present).
    pub fn retain_owned(&mut self, keep: &[bool]) {
        debug_assert_eq!(self.ghosts(), 0);
        let order: Vec<usize> = (0..self.owned).filter(|&i| keep[i]).collect();
        self.reorder(&order);
    }
}

impl<const D: usize> Particle<D> {
    /// A particle at rest in `position` with density `density` and mass `mass`.
    pub fn at_rest(id: u64, position: SVector<f64, D>, density: f64, mass: f64) -> Self {
        Particle {
            position,
            velocity: SVector::zeros(),
            density,
            mass,
            pressure: 0.0,
            id,
            boundary: false,
            acceleration: SVector::zeros(),
            vorticity: 0.0,
            axial_velocity: 0.0,
        }
    }
}

impl<const D: usize> Particles<D> {
    /// ½ Σ mᵢ |vᵢ|² over this rank's owned fluid particles, for `velocity` in place of
    /// theirs (the velocity of a stage inside a step).
    pub fn fluid_kinetic_energy(&self, velocity: &[SVector<f64, D>]) -> f64 {
        (0..self.owned())
            .filter(|&i| !self.boundary[i])
            .map(|i| 0.5 * self.mass[i] * velocity[i].norm_squared())
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const RATE: SchemeField = SchemeField {
        name: "rate",
        snapshot: true,
    };
    const ROW: SchemeField = SchemeField {
        name: "row",
        snapshot: false,
    };

    fn sample(id: u64) -> Particle<2> {
        Particle {
            position: SVector::<f64, 2>::new(1.0, -2.0),
            velocity: SVector::<f64, 2>::new(0.5, 0.25),
            density: 1.0,
            mass: 0.1,
            pressure: -3.0,
            id,
            boundary: id % 2 == 1,
            acceleration: SVector::<f64, 2>::new(-1.0, 2.0),
            vorticity: 0.25,
            axial_velocity: -0.75,
        }
    }

    fn with_scheme_fields(ids: impl Iterator<Item = u64>) -> Particles<2> {
        let mut particles = Particles::from_particles(ids.map(sample));
        particles.declare(&[RATE, ROW]);
        for (a, id) in particles.id.clone().iter().enumerate() {
            particles.field_mut(FieldId(0))[a] = 0.5 * *id as f64;
            particles.field_mut(FieldId(1))[a] = 7.0 + *id as f64;
        }
        particles
    }

    #[test]
    fn pack_round_trip_carries_every_field() {
        let particles = with_scheme_fields([123_456_789_012, 3].into_iter());
        let mut buffer = Vec::new();
        particles.pack(1, &mut buffer);
        particles.pack(0, &mut buffer);
        assert_eq!(buffer.len(), 2 * particles.packed_len());
        assert_eq!(particles.packed_len(), 3 * 2 + 7 + 2);
        let mut copy = Particles::with_fields(&[RATE, ROW]);
        copy.push_owned_packed(&buffer);
        assert_eq!(copy.get(0), particles.get(1));
        assert_eq!(copy.get(1), particles.get(0));
        let rate = copy.field_id("rate").unwrap();
        assert_eq!(copy.field(rate), &[1.5, 0.5 * 123_456_789_012.0]);
    }

    #[test]
    fn snapshot_round_trip_keeps_written_fields_and_zeroes_the_others() {
        let particles = with_scheme_fields([5, 6].into_iter());
        let columns = particles.snapshot_columns();
        let names: Vec<&str> = columns.iter().map(|c| c.name).collect();
        assert_eq!(
            names,
            [
                "points",
                "density",
                "mass",
                "pressure",
                "id",
                "boundary",
                "acceleration",
                "vorticity",
                "velocity",
                "rate"
            ]
        );
        let words: usize = columns.iter().map(|c| c.components).sum();
        assert!(words < MAX_SNAPSHOT_WORDS);
        let mut buffer = Vec::new();
        particles.pack_snapshot(1, &mut buffer);
        assert_eq!(buffer.len(), words);
        let mut copy = Particles::<2>::with_fields(&[RATE, ROW]);
        copy.push_snapshot(&buffer);
        assert_eq!(copy.get(0), particles.get(1));
        assert_eq!(copy.field(FieldId(0)), &[3.0]);
        assert_eq!(copy.field(FieldId(1)), &[0.0]);
        assert!(copy.all_finite());
    }

    #[test]
    fn owned_and_ghosts() {
        let mut particles = with_scheme_fields(0..4);
        let mut ghost = Vec::new();
        particles.pack(3, &mut ghost);
        particles.push_ghosts_packed(&ghost);
        assert_eq!((particles.owned(), particles.ghosts()), (4, 1));
        particles.drop_ghosts();
        assert_eq!(particles.field(FieldId(0)).len(), 4);
        particles.retain_owned(&[true, false, true, false]);
        assert_eq!(particles.id, vec![0, 2]);
        particles.reorder(&[1, 0]);
        assert_eq!(particles.id, vec![2, 0]);
        assert_eq!(particles.field(FieldId(1)), &[9.0, 7.0]);
    }
}
