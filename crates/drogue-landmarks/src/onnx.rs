//! Export a landmark network as a standard ONNX model (opset 13), so that other engines
//! (tract, onnxruntime, …) can run the same weights.
//!
//! The graph mirrors [`Network::forward`]: input `image` `[N, 1, S, S]` (grey, 0–1, the
//! box resampled as [`crate::box_input`] does); per branch four `Conv` → `Tanh`, with `Abs`
//! → `MaxPool 2×2` after the first three; each head `Concat`s the flattened third pooling and
//! fourth convolution of its branches, then `Gemm` → `Tanh` → `Gemm`; the output `landmarks`
//! `[N, K]` is the heads' outputs side by side (equation 4's box-normalised `x, y` pairs:
//! K = 96 — 16 hub then 32 rim landmarks — for MPDCNN, FlowNet and SMNet; 32 for SC1, 64 for
//! SC2). Other trunks hand their last stage on alone; a fully convolutional head (the
//! cascaded FCN's) runs `Conv 1×1` → `Tanh` → `Conv 1×1` on the last map, `Softmax` over
//! each landmark's cells and `MatMul` by the cells' positions. Node and initialiser names
//! are the checkpoint keys.
//!
//! The protobuf is written here directly (a few message types of `onnx.proto`), so the
//! export needs no dependency.

use drogue_nn::ParamSet;

use crate::config::{MapShape, Part, Readout};
use crate::net::Network;

/// ONNX IR version 7 goes with opset 13.
const IR_VERSION: i64 = 7;
const OPSET: i64 = 13;
/// `TensorProto.DataType.FLOAT`.
const FLOAT: i64 = 1;
/// `TensorProto.DataType.INT64`.
const INT64: i64 = 7;

/// A protobuf message being written.
#[derive(Default)]
struct Message(Vec<u8>);

impl Message {
    fn varint(&mut self, mut v: u64) {
        while v >= 0x80 {
            self.0.push((v as u8) | 0x80);
            v >>= 7;
        }
        self.0.push(v as u8);
    }

    fn key(&mut self, field: u64, wire: u64) {
        self.varint((field << 3) | wire);
    }

    fn int(&mut self, field: u64, v: i64) -> &mut Self {
        self.key(field, 0);
        self.varint(v as u64);
        self
    }

    fn bytes(&mut self, field: u64, b: &[u8]) -> &mut Self {
        self.key(field, 2);
        self.varint(b.len() as u64);
        self.0.extend_from_slice(b);
        self
    }

    fn string(&mut self, field: u64, s: &str) -> &mut Self {
        self.bytes(field, s.as_bytes())
    }

    fn message(&mut self, field: u64, m: &Message) -> &mut Self {
        self.bytes(field, &m.0)
    }
}

/// `AttributeProto` with an integer list (`type` INTS = 7) or an integer (INT = 2).
fn ints_attribute(name: &str, values: &[i64]) -> Message {
    let mut a = Message::default();
    a.string(1, name);
    for v in values {
        a.int(8, *v);
    }
    a.int(20, 7);
    a
}

fn int_attribute(name: &str, value: i64) -> Message {
    let mut a = Message::default();
    a.string(1, name).int(3, value).int(20, 2);
    a
}

fn node(op: &str, name: &str, inputs: &[&str], output: &str, attributes: &[Message]) -> Message {
    let mut n = Message::default();
    for i in inputs {
        n.string(1, i);
    }
    n.string(2, output).string(3, name).string(4, op);
    for a in attributes {
        n.message(5, a);
    }
    n
}

fn tensor(name: &str, dims: &[usize], values: &[f32]) -> Message {
    let mut t = Message::default();
    for d in dims {
        t.int(1, *d as i64);
    }
    t.int(2, FLOAT).string(8, name);
    let raw: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    t.bytes(9, &raw);
    t
}

fn int64_tensor(name: &str, values: &[i64]) -> Message {
    let mut t = Message::default();
    t.int(1, values.len() as i64).int(2, INT64).string(8, name);
    let raw: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    t.bytes(9, &raw);
    t
}

/// `ValueInfoProto` of a float tensor; `None` dimensions are the symbolic batch `N`.
fn value_info(name: &str, dims: &[Option<usize>]) -> Message {
    let mut shape = Message::default();
    for d in dims {
        let mut dim = Message::default();
        match d {
            Some(v) => dim.int(1, *v as i64),
            None => dim.string(2, "N"),
        };
        shape.message(1, &dim);
    }
    let mut tensor_type = Message::default();
    tensor_type.int(1, FLOAT).message(2, &shape);
    let mut type_proto = Message::default();
    type_proto.message(1, &tensor_type);
    let mut v = Message::default();
    v.string(1, name).message(2, &type_proto);
    v
}

/// A head's two layers on `x`: `{head}.{layer}1` → `Tanh` → `{head}.{layer}2`, each an `op`
/// node (`Gemm` for `fc`, `Conv 1×1` for `pointwise`) with `attribute`. Returns the
/// output's name.
fn head_layers(
    (op, attribute): (&str, &Message),
    head: &str,
    layer: &str,
    x: &str,
    nodes: &mut Vec<Message>,
) -> String {
    let mut x = x.to_string();
    for i in 1..=2 {
        let name = format!("{head}.{layer}{i}");
        let (w, b) = (format!("{name}.weight"), format!("{name}.bias"));
        nodes.push(node(
            op,
            &name,
            &[&x, &w, &b],
            &name,
            std::slice::from_ref(attribute),
        ));
        x = name;
        if i == 1 {
            let tanh = format!("{x}.tanh");
            nodes.push(node("Tanh", &tanh, &[&x], &tanh, &[]));
            x = tanh;
        }
    }
    x
}

impl Network {
    /// A fully convolutional head's nodes on the map `x`: `Conv 1×1` → `Tanh` → `Conv 1×1`
    /// (one score map per landmark), `Flatten` to one row per landmark, `Softmax` over the
    /// cells, `MatMul` by the cells' normalised positions, `Reshape` to `[N, outputs]`.
    /// Returns the output's name.
    fn heatmap_nodes(
        &self,
        head: &str,
        x: &str,
        map: MapShape,
        outputs: usize,
        graph: &mut Message,
        nodes: &mut Vec<Message>,
    ) -> String {
        let x = head_layers(
            ("Conv", &ints_attribute("kernel_shape", &[1, 1])),
            head,
            "pointwise",
            x,
            nodes,
        );
        let rows = format!("{head}.scores");
        nodes.push(node(
            "Flatten",
            &rows,
            &[&x],
            &rows,
            &[int_attribute("axis", 2)],
        ));
        let softmax = format!("{head}.softmax");
        nodes.push(node(
            "Softmax",
            &softmax,
            &[&rows],
            &softmax,
            &[int_attribute("axis", 1)],
        ));
        let grid = format!("{head}.grid");
        let cells: Vec<f32> = (0..map.area())
            .flat_map(|a| {
                let (x, y) = map.cell(a);
                [x, y]
            })
            .collect();
        graph.message(5, &tensor(&grid, &[map.area(), 2], &cells));
        let points = format!("{head}.points");
        nodes.push(node("MatMul", &points, &[&softmax, &grid], &points, &[]));
        let shape = format!("{head}.shape");
        graph.message(5, &int64_tensor(&shape, &[-1, outputs as i64]));
        let out = format!("{head}.landmarks");
        nodes.push(node("Reshape", &out, &[&points, &shape], &out, &[]));
        out
    }

    /// The network as an ONNX model (the bytes of a `.onnx` file); see the module docs.
    ///
    /// ```
    /// # use drogue_nn::ParamSet;
    /// use drogue_landmarks::{Arch, NetConfig, Network};
    /// let net = Network::new(NetConfig::preset(Arch::Mpdcnn)).unwrap();
    /// let bytes = net.to_onnx();
    /// assert!(bytes.len() > 4 * net.parameter_count());
    /// ```
    pub fn to_onnx(&self) -> Vec<u8> {
        let mut graph = Message::default();
        graph.string(2, &format!("drogue-{}", self.config.arch.name()));
        let side = self.config.input;
        let parameters = self.parameters();
        let shapes = self.parameter_shapes();
        for ((name, values), dims) in parameters.iter().zip(&shapes) {
            graph.message(5, &tensor(name, dims, values));
        }
        let pool = [
            ints_attribute("kernel_shape", &[2, 2]),
            ints_attribute("strides", &[2, 2]),
        ];
        let mut nodes = Vec::new();
        // Per branch, the names of its flattened features (Flat3 and Flat4 in the paper's
        // networks: `flat{i}` is conv i's stage output), and of its last tapped map.
        let mut flats: Vec<Vec<String>> = Vec::new();
        let mut maps: Vec<String> = Vec::new();
        for (branch, convs) in self.layout.branches.iter().zip(&self.branches) {
            let mut x = "image".to_string();
            let mut taps = Vec::new();
            for (i, conv) in convs.iter().enumerate() {
                let layer = format!("{branch}.conv{}", i + 1);
                let (w, b) = (format!("{layer}.weight"), format!("{layer}.bias"));
                let k = conv.kernel as i64;
                nodes.push(node(
                    "Conv",
                    &layer,
                    &[&x, &w, &b],
                    &layer,
                    &[ints_attribute("kernel_shape", &[k, k])],
                ));
                let tanh = format!("{layer}.tanh");
                nodes.push(node("Tanh", &tanh, &[&layer], &tanh, &[]));
                x = tanh;
                if self.shape.pools[i] {
                    let abs = format!("{layer}.abs");
                    nodes.push(node("Abs", &abs, &[&x], &abs, &[]));
                    let pooled = format!("{branch}.maxp{}", i + 1);
                    nodes.push(node("MaxPool", &pooled, &[&abs], &pooled, &pool));
                    x = pooled;
                }
                if self.shape.taps.iter().any(|t| t.conv == i) {
                    maps.push(x.clone());
                    let flat = format!("{branch}.flat{}", i + 1);
                    nodes.push(node(
                        "Flatten",
                        &flat,
                        &[&x],
                        &flat,
                        &[int_attribute("axis", 1)],
                    ));
                    taps.push(flat);
                }
            }
            flats.push(taps);
        }
        let mut head_outputs = Vec::new();
        let mut outputs = 0;
        for h in &self.layout.heads {
            let x = match h.readout {
                Readout::Heatmap(map) => self.heatmap_nodes(
                    h.name,
                    &maps[h.sources[0]],
                    map,
                    h.outputs,
                    &mut graph,
                    &mut nodes,
                ),
                Readout::Dense => {
                    let sources: Vec<&str> = h
                        .sources
                        .iter()
                        .flat_map(|&b| flats[b].iter().map(String::as_str))
                        .collect();
                    let features = format!("{}.features", h.name);
                    nodes.push(node(
                        "Concat",
                        &features,
                        &sources,
                        &features,
                        &[int_attribute("axis", 1)],
                    ));
                    head_layers(
                        ("Gemm", &int_attribute("transB", 1)),
                        h.name,
                        "fc",
                        &features,
                        &mut nodes,
                    )
                }
            };
            outputs += h.outputs;
            head_outputs.push((h.part, x));
        }
        // Hub values first, as in `forward`.
        head_outputs.sort_by_key(|(part, _)| !matches!(part, Part::Inner));
        let names: Vec<&str> = head_outputs.iter().map(|(_, n)| n.as_str()).collect();
        nodes.push(node(
            "Concat",
            "landmarks",
            &names,
            "landmarks",
            &[int_attribute("axis", 1)],
        ));
        for n in &nodes {
            graph.message(1, n);
        }
        graph.message(
            11,
            &value_info("image", &[None, Some(1), Some(side), Some(side)]),
        );
        graph.message(12, &value_info("landmarks", &[None, Some(outputs)]));
        let mut opset = Message::default();
        opset.string(1, "").int(2, OPSET);
        let mut model = Message::default();
        model
            .int(1, IR_VERSION)
            .string(2, "drogue")
            .string(3, env!("CARGO_PKG_VERSION"))
            .message(7, &graph)
            .message(8, &opset);
        for (key, value) in [
            ("arch", self.config.arch.name().to_string()),
            ("scheme", self.config.scheme.to_string()),
            ("input", side.to_string()),
        ] {
            let mut entry = Message::default();
            entry.string(1, key).string(2, &value);
            model.message(14, &entry);
        }
        model.0
    }
}
